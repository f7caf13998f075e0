"""Problem plugins: how a problem (a system, its tasks and a scenario) is declared with named
parameters, found by name, given its controllers and simulated.
"""

from .discovery import ENTRY_POINT_GROUP, load_problem, plugins
from .parameters import Parameters, parse_value, split_override
from .problem import Problem, ProblemPlugin, Scenario

__all__ = ["ENTRY_POINT_GROUP", "Parameters", "Problem", "ProblemPlugin", "Scenario", "load_problem",
           "parse_value", "plugins", "split_override"]
