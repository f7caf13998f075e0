"""Controllers by name: each factory builds a controller for a problem from its parameters."""
from __future__ import annotations

from typing import Callable

from .errors import UnknownNameError
from .nominal import MinNormLaw, PDLaw
from .problem import Problem


def _pd(problem: Problem, **options):
    p = problem.params
    return PDLaw(problem.system, problem.hierarchy, kp=p["kp"], kd=p["kd"], **options)


def _nominal(problem: Problem, **options):
    return MinNormLaw(problem.system, problem.hierarchy, **options)


#: name -> (factory, one-line description)
CONTROLLERS: dict[str, tuple[Callable, str]] = {
    "pd": (_pd, "feedback linearization (39) with PD task commands (65)"),
    "nominal": (_nominal, "the nominal min-norm RES-CLF task-priority law (51)"),
}


def make_controller(name: str, problem: Problem, **options):
    """Build the controller ``name`` for ``problem``; unknown names list the valid ones."""
    if name not in CONTROLLERS:
        raise UnknownNameError("controller", name, CONTROLLERS)
    return CONTROLLERS[name][0](problem, **options)
