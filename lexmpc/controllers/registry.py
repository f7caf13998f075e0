"""Controllers by name: what ``--controller NAME`` and :func:`make_controller` build.

The registry knows each controller's class by module path, so listing them imports no solver.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from ..exceptions import UnknownNameError
from ..model.system import System
from ..tasks.hierarchy import Hierarchy
from .base import Controller


@dataclass(frozen=True)
class ControllerEntry:
    """A controller of the registry: its class (by module path), a one-line summary, and the
    options the command line may set for it.
    """

    module: str
    cls: str
    summary: str
    cli_options: tuple[str, ...] = ()

    def load(self) -> type[Controller]:
        """The controller's class (imports its module)."""
        return getattr(importlib.import_module(self.module), self.cls)


#: the references u_ref of the pointwise CLF-QP's cost |u - u_ref|^2 (its option ``reference``)
POINTWISE_REFERENCES = ("zero", "gravity", "nominal")

#: name -> entry, in the order of the paper's comparison
CONTROLLERS: dict[str, ControllerEntry] = {
    "pd": ControllerEntry("lexmpc.controllers.nominal", "PDLaw",
                          "feedback linearization (39) with PD task commands (65)", ("kp", "kd")),
    "nominal": ControllerEntry("lexmpc.controllers.nominal", "MinNormLaw",
                               "the nominal min-norm RES-CLF task-priority law (51)"),
    "pointwise": ControllerEntry("lexmpc.controllers.pointwise", "PointwiseCLFQP",
                                 "the pointwise hierarchical CLF-QP (14)-(15)",
                                 ("solver", "rate_weight", "rate_max", "reference")),
    "mpc": ControllerEntry("lexmpc.controllers.mpc.controller", "LexMPC",
                           "the lexicographic CLF-MPC of Algorithm 1 (17)-(18)",
                           ("solver", "horizon", "intervals", "sqp_iterations", "sqp_backtracks", "mode", "deadline",
                            "condensed", "compiled_sqp", "input_weight", "rate_weight", "rate_max",
                            "sqp_rescue")),
}


def make_controller(name: str, system: System, hierarchy: Hierarchy, **options: Any) -> Controller:
    """Build the controller ``name``; unknown names list the valid ones.

    Args:
        name: one of :data:`CONTROLLERS`.
        system: the model.
        hierarchy: the tasks.
        **options: the controller's keyword options (``kp``, ``horizon``, ``barriers``, ...).

    Returns:
        The controller.
    """
    if name not in CONTROLLERS:
        raise UnknownNameError("controller", name, CONTROLLERS)
    return CONTROLLERS[name].load()(system, hierarchy, **options)  # type: ignore[call-arg]
