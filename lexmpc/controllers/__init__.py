"""The controllers: the base interface and its typed results, the nominal laws, the pointwise CLF-QP
and the lexicographic MPC, and the registry by name.

The QP controllers (which import CVXPY) are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .base import Controller, Fallback, FallbackKind, LevelReport, Status, StepResult
from .nominal import MinNormLaw, PDLaw, TaskPriorityLaw
from .registry import CONTROLLERS, make_controller
from .stack import NullSpaceStack

__all__ = ["CONTROLLERS", "Controller", "Fallback", "FallbackKind", "LevelReport", "LexMPC", "MinNormLaw",
           "NullSpaceStack", "PDLaw", "PointwiseCLFQP", "Status", "StepResult", "TaskPriorityLaw",
           "make_controller"]

_LAZY = {"PointwiseCLFQP": "lexmpc.controllers.pointwise", "LexMPC": "lexmpc.controllers.mpc.controller"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'lexmpc.controllers' has no attribute {name!r}")


if TYPE_CHECKING:
    from .mpc.controller import LexMPC
    from .pointwise import PointwiseCLFQP
