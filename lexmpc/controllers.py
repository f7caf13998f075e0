"""Controllers by name: each factory builds a controller for a problem from its parameters."""
from __future__ import annotations

from typing import Callable

from .errors import UnknownNameError
from .mpc import LexMPC
from .nominal import MinNormLaw, PDLaw
from .pointwise import PointwiseCLFQP
from .problem import Problem


def _pd(problem: Problem, **options):
    p = problem.params
    options.setdefault("barriers", problem.barriers)
    return PDLaw(problem.system, problem.hierarchy, kp=p["kp"], kd=p["kd"], **options)


def _nominal(problem: Problem, **options):
    options.setdefault("barriers", problem.barriers)
    return MinNormLaw(problem.system, problem.hierarchy, **options)


def _pointwise(problem: Problem, **options):
    options.setdefault("barriers", problem.barriers)
    return PointwiseCLFQP(problem.system, problem.hierarchy, **options)


def _mpc(problem: Problem, **options):
    options.setdefault("phi", problem.params["phi"])
    options.setdefault("barriers", problem.barriers)
    return LexMPC(problem.system, problem.hierarchy, **options)


#: name -> (factory, one-line description)
CONTROLLERS: dict[str, tuple[Callable, str]] = {
    "pd": (_pd, "feedback linearization (39) with PD task commands (65)"),
    "nominal": (_nominal, "the nominal min-norm RES-CLF task-priority law (51)"),
    "pointwise": (_pointwise, "the pointwise hierarchical CLF-QP (14)-(15)"),
    "mpc": (_mpc, "the lexicographic CLF-MPC of Algorithm 1 (17)-(18)"),
}
#: the options each controller accepts from the command line (name -> keyword arguments)
CLI_OPTIONS = {"pd": (), "nominal": (), "pointwise": ("solver",),
               "mpc": ("solver", "horizon", "intervals", "sqp_iterations", "mode", "deadline")}


def make_controller(name: str, problem: Problem, **options):
    """Build the controller ``name`` for ``problem``; unknown names list the valid ones. Options not
    given take the problem's own defaults (``problem.controller_defaults``), then the controller's."""
    if name not in CONTROLLERS:
        raise UnknownNameError("controller", name, CONTROLLERS)
    for key, value in problem.controller_defaults.get(name, {}).items():
        options.setdefault(key, value)
    return CONTROLLERS[name][0](problem, **options)
