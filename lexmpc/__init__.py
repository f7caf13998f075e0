"""lexmpc: strict task-priority control of redundant robots with CLFs and lexicographic MPC.

The pieces, named after the paper ("Model Predictive Task-Priority Control using Control Lyapunov
Functions"): a :class:`System` plugin, :class:`Task` outputs in a :class:`Hierarchy`, RES-CLFs
(:class:`ResClf`), the nominal laws (:class:`PDLaw`, :class:`MinNormLaw`), the closed loop
(:func:`simulate`) and its :class:`Log`.
"""
from .clf import ResClf, min_norm
from .controller import Controller, StepResult
from .controllers import CONTROLLERS, make_controller
from .errors import LexMPCError, SolverError, SpecError, UnknownNameError
from .nominal import MinNormLaw, PDLaw, TaskPriorityLaw
from .problem import Problem, ProblemPlugin, Scenario, load_problem, plugins
from .setpoints import Constant, Steps, Trajectory
from .simulate import Log, simulate
from .stack import NullSpaceStack
from .system import System
from .tasks import Hierarchy, Output, Task
from .taskspace import References, TaskSpace

__version__ = "0.1.0"
