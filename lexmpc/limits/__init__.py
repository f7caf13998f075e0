"""Safety limits: joint position and velocity limits as barrier rows, and the one safety filter.

:class:`SafetyFilter` (which builds a QP, so imports CVXPY) is imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .joint_limits import JointLimits

__all__ = ["FilterOutcome", "JointLimits", "SafetyFilter"]


def __getattr__(name: str) -> Any:
    if name in ("SafetyFilter", "FilterOutcome"):
        return getattr(importlib.import_module("lexmpc.limits.safety_filter"), name)
    raise AttributeError(f"module 'lexmpc.limits' has no attribute {name!r}")


if TYPE_CHECKING:
    from .safety_filter import FilterOutcome, SafetyFilter
