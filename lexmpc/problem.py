"""Problems: a system, a task hierarchy and a scenario, built by a plugin from named parameters.

A plugin is a module in the ``problems`` package (or any module registered under the entry-point
group ``lexmpc.problems``) that defines ``PLUGIN = ProblemPlugin(...)``. Plugins are found by name:

    >>> from lexmpc.problem import load_problem
    >>> problem = load_problem("cart-arm", {"m0": 3.0})
"""
from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass, field
from importlib import metadata
from typing import Callable

import numpy as np

from .errors import SpecError, UnknownNameError
from .params import Parameters
from .system import System
from .tasks import Hierarchy
from .taskspace import References
from .validate import finite_vector, positive


@dataclass
class Scenario:
    """Initial state, set-point schedules (task name -> Schedule), duration and sampling of a run.

    ``dt`` is the control period (zero-order hold); the plant is integrated with ``substeps`` RK4
    steps per period.
    """

    q0: np.ndarray
    dq0: np.ndarray
    setpoints: dict
    duration: float
    dt: float = 0.02
    substeps: int = 10

    def validated(self, system: System, hierarchy: Hierarchy) -> tuple[np.ndarray, References]:
        """Check every field against the system and hierarchy; return (x0, references)."""
        q0 = finite_vector("q0", self.q0, system.n)
        dq0 = finite_vector("dq0", self.dq0, system.n)
        positive("duration", self.duration)
        positive("dt", self.dt)
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise SpecError("substeps", f"must be a whole number >= 1, got {self.substeps!r}")
        self.substeps = int(self.substeps)
        return np.concatenate([q0, dq0]), References(hierarchy, self.setpoints)


@dataclass
class Problem:
    """Everything a run needs; ``params`` records the values used (defaults and overrides)."""

    name: str
    system: System
    hierarchy: Hierarchy
    scenario: Scenario
    params: Parameters
    #: figure labels: {"tasks": {task: [label per component]}, "titles": {task: title}, "inputs": [..]}
    labels: dict = field(default_factory=dict)
    #: joint limits as barrier rows (lexmpc.barriers.JointLimits), or None
    barriers: object = None
    #: the problem's own defaults of controller options, {controller name: {option: value}}; what the
    #: caller gives wins (e.g. the Panda's MPC uses CLARABEL: OSQP hits its iteration limit there)
    controller_defaults: dict = field(default_factory=dict)


@dataclass
class ProblemPlugin:
    """A named problem: its one-line summary, its parameters and how to build it from them."""

    name: str
    summary: str
    defaults: dict
    build: Callable[[Parameters], Problem]
    docs: dict = field(default_factory=dict)

    def make(self, overrides=None) -> Problem:
        params = Parameters(self.defaults, self.docs)
        if overrides:
            params.update(overrides)
        problem = self.build(params)
        if problem.barriers is None and all(k in params.values for k in ("q_min", "q_max", "dq_max")):
            from .barriers import JointLimits
            lim = JointLimits(problem.system.n, params["q_min"], params["q_max"], params["dq_max"])
            problem.barriers = lim if lim.count else None
        return problem


def _discover() -> dict[str, ProblemPlugin]:
    found: dict[str, ProblemPlugin] = {}
    try:
        import problems as pkg
    except ImportError:      # the package ships with lexmpc; guard only for odd installs
        pkg = None
    if pkg is not None:
        for mod in pkgutil.iter_modules(pkg.__path__):
            module = importlib.import_module(f"problems.{mod.name}")
            plugin = getattr(module, "PLUGIN", None)
            if isinstance(plugin, ProblemPlugin):
                found[plugin.name] = plugin
    for ep in metadata.entry_points(group="lexmpc.problems"):
        plugin = ep.load()
        if isinstance(plugin, ProblemPlugin):
            found.setdefault(plugin.name, plugin)
    return found


def plugins() -> dict[str, ProblemPlugin]:
    """All plugins, by name."""
    return _discover()


def load_problem(name: str, overrides=None) -> Problem:
    """Build the problem ``name`` with parameter overrides (a dict or ``KEY=VALUE`` strings)."""
    found = plugins()
    if name not in found:
        raise UnknownNameError("problem", name, found)
    return found[name].make(overrides)
