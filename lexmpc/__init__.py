"""lexmpc: strict task-priority control of redundant robots with CLFs and lexicographic MPC.

The pieces, named after the paper ("Model Predictive Task-Priority Control using Control Lyapunov
Functions"): a :class:`System` (19), :class:`Task` outputs in a :class:`Hierarchy` with their
RES-CLFs (43)-(46), :class:`References`, the controllers (:class:`PDLaw` (65), :class:`MinNormLaw`
(51), :class:`PointwiseCLFQP` (14)-(15), :class:`LexMPC` (Algorithm 1)), joint limits
(:class:`JointLimits`), the closed loop (:func:`simulate`) and its :class:`Log`.

Every name is imported on first use, so ``import lexmpc`` is quick and imports no solver: CVXPY is
imported when a QP controller or a safety filter is built.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: public name -> the module that defines it
_EXPORTS = {
    # the model
    "System": "lexmpc.model.system",
    "PinocchioSystem": "lexmpc.model.pinocchio",
    # the spec
    "Output": "lexmpc.tasks.output",
    "Task": "lexmpc.tasks.task",
    "Hierarchy": "lexmpc.tasks.hierarchy",
    "ResClf": "lexmpc.tasks.clf",
    "References": "lexmpc.tasks.references",
    "Schedule": "lexmpc.tasks.references",
    "Constant": "lexmpc.tasks.references",
    "Steps": "lexmpc.tasks.references",
    "Trajectory": "lexmpc.tasks.references",
    "TaskSpace": "lexmpc.tasks.taskspace",
    "Coordinate": "lexmpc.tasks.kinds",
    "Posture": "lexmpc.tasks.kinds",
    "FramePosition": "lexmpc.tasks.frames",
    "FrameOrientation": "lexmpc.tasks.frames",
    "CentreOfMass": "lexmpc.tasks.frames",
    # limits
    "JointLimits": "lexmpc.limits.joint_limits",
    # controllers and their results
    "Controller": "lexmpc.controllers.base",
    "StepResult": "lexmpc.controllers.base",
    "LevelReport": "lexmpc.controllers.base",
    "Status": "lexmpc.controllers.base",
    "Fallback": "lexmpc.controllers.base",
    "FallbackKind": "lexmpc.controllers.base",
    "NullSpaceStack": "lexmpc.controllers.stack",
    "TaskPriorityLaw": "lexmpc.controllers.nominal",
    "PDLaw": "lexmpc.controllers.nominal",
    "MinNormLaw": "lexmpc.controllers.nominal",
    "PointwiseCLFQP": "lexmpc.controllers.pointwise",
    "LexMPC": "lexmpc.controllers.mpc.controller",
    "CONTROLLERS": "lexmpc.controllers.registry",
    "make_controller": "lexmpc.controllers.registry",
    # the closed loop
    "Log": "lexmpc.simulation",
    "simulate": "lexmpc.simulation",
    # plugin problems
    "Problem": "lexmpc.problem.problem",
    "ProblemPlugin": "lexmpc.problem.problem",
    "Scenario": "lexmpc.problem.problem",
    "Parameters": "lexmpc.problem.parameters",
    "plugins": "lexmpc.problem.discovery",
    "load_problem": "lexmpc.problem.discovery",
    # exceptions
    "LexMPCError": "lexmpc.exceptions",
    "SpecError": "lexmpc.exceptions",
    "UnknownNameError": "lexmpc.exceptions",
    "SolverError": "lexmpc.exceptions",
    "MissingExtraError": "lexmpc.exceptions",
}

__all__ = [
    "CONTROLLERS",
    "CentreOfMass",
    "Constant",
    "Controller",
    "Coordinate",
    "Fallback",
    "FallbackKind",
    "FrameOrientation",
    "FramePosition",
    "Hierarchy",
    "JointLimits",
    "LevelReport",
    "LexMPC",
    "LexMPCError",
    "Log",
    "MinNormLaw",
    "MissingExtraError",
    "NullSpaceStack",
    "Output",
    "PDLaw",
    "Parameters",
    "PinocchioSystem",
    "PointwiseCLFQP",
    "Posture",
    "Problem",
    "ProblemPlugin",
    "References",
    "ResClf",
    "Scenario",
    "Schedule",
    "SolverError",
    "SpecError",
    "Status",
    "StepResult",
    "Steps",
    "System",
    "Task",
    "TaskPriorityLaw",
    "TaskSpace",
    "Trajectory",
    "UnknownNameError",
    "load_problem",
    "make_controller",
    "plugins",
    "simulate",
]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'lexmpc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value              # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


if TYPE_CHECKING:                        # what type checkers and IDEs see
    from .controllers.base import Controller, Fallback, FallbackKind, LevelReport, Status, StepResult
    from .controllers.mpc.controller import LexMPC
    from .controllers.nominal import MinNormLaw, PDLaw, TaskPriorityLaw
    from .controllers.pointwise import PointwiseCLFQP
    from .controllers.registry import CONTROLLERS, make_controller
    from .controllers.stack import NullSpaceStack
    from .exceptions import LexMPCError, MissingExtraError, SolverError, SpecError, UnknownNameError
    from .limits.joint_limits import JointLimits
    from .model.pinocchio import PinocchioSystem
    from .model.system import System
    from .problem.discovery import load_problem, plugins
    from .problem.parameters import Parameters
    from .problem.problem import Problem, ProblemPlugin, Scenario
    from .simulation import Log, simulate
    from .tasks.clf import ResClf
    from .tasks.frames import CentreOfMass, FrameOrientation, FramePosition
    from .tasks.hierarchy import Hierarchy
    from .tasks.kinds import Coordinate, Posture
    from .tasks.output import Output
    from .tasks.references import Constant, References, Schedule, Steps, Trajectory
    from .tasks.task import Task
    from .tasks.taskspace import TaskSpace
