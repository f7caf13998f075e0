"""Input rates: the smoothing term and the rate bounds of the MPC levels and the pointwise CLF-QP.

With u_prev the input the controller returned at its previous step, dt the time since then (the
control period), h the MPC's interval, W = diag(w) the rate weights and r the rate bounds (units of
u per second, one per input):

    rate cost     |u_0 - u_prev|_W^2 / dt  +  sum_{k=0}^{N-2} |u_{k+1} - u_k|_W^2 / h
    rate bounds   |u_0 - u_prev| <= r dt,     |u_{k+1} - u_k| <= r h

(the pointwise CLF-QP has the first terms only). The first-step terms need a previous input: after
:meth:`InputMemory.forget` (a controller's reset) and when the last step is older than
:data:`MAX_AGE`, the first step has none. Both are linear or quadratic in u, so the first-step CLF
and priority rows stay exactly as they are; the bounds are hard in every level.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..exceptions import SpecError
from ..validation import float_array

#: a previous input older than this [s] is not used (the loop was paused or restarted)
MAX_AGE = 1.0
#: the bound given to a QP for "no bound" where a Parameter must be finite
FREE = 1e6


@dataclass(frozen=True)
class InputRates:
    """Rate weights and rate bounds, one per input.

    Attributes:
        weight: w >= 0 of the rate cost.
        max: r > 0 of the rate bounds (inf: none).
    """

    weight: np.ndarray
    max: np.ndarray

    @classmethod
    def build(cls, nu: int, rate_weight: Any = 0.0, rate_max: Any = None) -> InputRates | None:
        """Check the options of a controller; None when neither is set (the paper's formulation).

        Args:
            nu: the number of inputs.
            rate_weight: a number or one per input, >= 0.
            rate_max: a number or one per input, > 0 (inf or None: no bound).
        """
        weight = _per_input("rate_weight", 0.0 if rate_weight is None else rate_weight, nu)
        if np.any(~np.isfinite(weight)) or np.any(weight < 0):
            raise SpecError("rate_weight", f"must be finite and >= 0, got {weight.tolist()}")
        bound = np.full(nu, np.inf) if rate_max is None else _per_input("rate_max", rate_max, nu)
        if np.any(np.isnan(bound)) or np.any(bound <= 0):
            raise SpecError("rate_max", f"must be > 0 (inf for no bound), got {bound.tolist()}")
        if not np.any(weight > 0) and not np.any(np.isfinite(bound)):
            return None
        return cls(weight, bound)

    @property
    def has_cost(self) -> bool:
        """Some input has a rate weight."""
        return bool(np.any(self.weight > 0))

    @property
    def bounded(self) -> np.ndarray:
        """The inputs with a rate bound (a boolean mask)."""
        return np.isfinite(self.max)

    @property
    def has_bounds(self) -> bool:
        """Some input has a rate bound."""
        return bool(np.any(self.bounded))


def _per_input(field: str, value: Any, nu: int) -> np.ndarray:
    arr = float_array(field, value, f"a number or {nu} numbers")
    if arr.ndim == 0:
        return np.full(nu, float(arr))
    if arr.shape != (nu,):
        raise SpecError(field, f"expected a number or {nu} numbers, got {np.asarray(value).tolist()}")
    return arr.copy()


@dataclass(frozen=True)
class StepRates:
    """The rates at one step: the options, the previous input and the interval h of a horizon.

    Attributes:
        rates: the options.
        u_prev: the previous input, or None (no first-step terms).
        dt: the time since the previous input [s] (meaningful with ``u_prev``).
        h: the interval between the inputs of a horizon [s].
        u_min: lower input bounds.
        u_max: upper input bounds.
    """

    rates: InputRates
    u_prev: np.ndarray | None
    dt: float
    h: float
    u_min: np.ndarray
    u_max: np.ndarray

    # ----- the first step -----------------------------------------------------------------------
    def first_weight(self) -> np.ndarray:
        """sqrt(w / dt) per input, the scale of u_0 - u_prev in the cost (zeros without u_prev)."""
        if self.u_prev is None:
            return np.zeros_like(self.rates.weight)
        return np.sqrt(self.rates.weight / self.dt)

    def first_box(self) -> tuple[np.ndarray, np.ndarray]:
        """The inputs u_0 allowed: [u_prev - r dt, u_prev + r dt] within U (U without u_prev)."""
        lo, hi = self.u_min.copy(), self.u_max.copy()
        if self.u_prev is not None:
            step = self.rates.max * self.dt
            lo = np.maximum(lo, self.u_prev - step)
            hi = np.minimum(hi, self.u_prev + step)
        return lo, hi

    def first_box_finite(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`first_box` with infinite entries replaced by -/+ :data:`FREE` (for QP Parameters)."""
        lo, hi = self.first_box()
        return np.maximum(lo, -FREE), np.minimum(hi, FREE)

    # ----- along a horizon ----------------------------------------------------------------------
    def limit(self, U: np.ndarray, start: int = 0) -> np.ndarray:
        """U (N, nu) with u_k clipped, in order from k = ``start``, to the rate bounds from u_{k-1}
        (u_prev for k = 0) and to U: a sequence that meets every rate bound.
        """
        if not self.rates.has_bounds:
            return U
        U = U.copy()
        step = self.rates.max * self.h
        for k in range(start, U.shape[0]):
            if k == 0:
                lo, hi = self.first_box()
            else:
                lo = np.maximum(self.u_min, U[k - 1] - step)
                hi = np.minimum(self.u_max, U[k - 1] + step)
            U[k] = np.clip(U[k], lo, hi)
        return U

    def meets(self, U: np.ndarray, tol: float = 1e-9) -> bool:
        """U (N, nu) meets the rate bounds (first step and horizon) within tol."""
        if not self.rates.has_bounds:
            return True
        lo, hi = self.first_box()
        if np.any(U[0] < lo - tol) or np.any(U[0] > hi + tol):
            return False
        return bool(np.all(np.abs(np.diff(U, axis=0)) <= self.rates.max * self.h + tol))

    def cost(self, U: np.ndarray) -> np.ndarray | float:
        """The rate cost of U (..., N, nu): one value per leading index (a float for one sequence)."""
        w = self.rates.weight
        c = np.sum(w * np.diff(U, axis=-2) ** 2, axis=(-2, -1)) / self.h
        if self.u_prev is not None:
            c = c + np.sum(w * (U[..., 0, :] - self.u_prev) ** 2, axis=-1) / self.dt
        return c if np.ndim(c) else float(c)


class InputMemory:
    """The input a controller returned last, and when (for the first-step rate terms)."""

    def __init__(self) -> None:
        self._u: np.ndarray | None = None
        self._t = 0.0

    def previous(self, t: float) -> tuple[np.ndarray | None, float]:
        """(u_prev, dt) for a step at t, or (None, 0) when there is no recent previous input."""
        if self._u is None or not (0.0 < t - self._t <= MAX_AGE):
            return None, 0.0
        return self._u, t - self._t

    def remember(self, t: float, u: np.ndarray) -> None:
        """The input returned at t."""
        self._u, self._t = np.array(u, dtype=float), float(t)

    def forget(self) -> None:
        """No previous input (a new run)."""
        self._u = None
