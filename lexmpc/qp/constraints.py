"""Constraints every lexmpc QP shares: the input box U = {u_min <= u <= u_max}."""

from __future__ import annotations

import cvxpy as cp
import numpy as np


def input_box(u: cp.Expression, u_min: np.ndarray, u_max: np.ndarray) -> dict[str, cp.Constraint]:
    """The finite entries of u_min <= u <= u_max as constraints (infinite bounds give none).

    Args:
        u: the input variable (or stacked inputs).
        u_min: lower bounds, one per entry of u (-inf: none).
        u_max: upper bounds, one per entry of u (inf: none).

    Returns:
        ``{"u_min": ..., "u_max": ...}`` with the constraints that exist, lower first.
    """
    lo, hi = np.isfinite(u_min), np.isfinite(u_max)
    out = {}
    if lo.any():
        out["u_min"] = u[np.nonzero(lo)[0]] >= u_min[lo]
    if hi.any():
        out["u_max"] = u[np.nonzero(hi)[0]] <= u_max[hi]
    return out
