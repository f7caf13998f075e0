"""Joint position and velocity limits as control-barrier-function rows, linear in u at the current state.

Position limit q_i <= q_max,i with h = q_max,i - margin - q_i (relative degree two), exponential CBF:

    hdd + k1 hd + k0 h >= 0   <=>   e_i^T M^-1 u <= e_i^T M^-1 (C dq + G) - k1 dq_i + k0 (q_max,i - margin - q_i)

and likewise for q_i >= q_min,i; velocity limit |dq_i| <= dq_max,i with h = dq_max,i - dq_i (relative
degree one): hd + kv h >= 0. The rows enter every level of the pointwise CLF-QP as hard rows above
all tasks (the highest priority). The conditions hold in continuous time; the control is held over a
period, so a small ``margin`` (default 1e-3 rad) keeps the sampled closed loop inside the true limit.

Along an MPC horizon the same limits are linear in the predicted states x_k = (q_k, dq_k):
``state_rows`` gives S x_k <= b (q_k <= q_max - margin, -q_k <= -(q_min + margin), |dq_k| <= dq_max),
in the same order as ``rows``. The safety filter that keeps these rows for a law's input is
:class:`lexmpc.limits.safety_filter.SafetyFilter`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import SpecError
from ..validation import float_array, positive, whole_number

if TYPE_CHECKING:
    from ..tasks.taskspace import TaskSpace


class JointLimits:
    """q_min <= q <= q_max and |dq| <= dq_max (infinite entries: no limit), as barrier rows.

    Args:
        n: the number of joints (coordinates).
        q_min: lower position limits, a number or n (default none).
        q_max: upper position limits.
        dq_max: velocity limits |dq_i| <= dq_max,i (> 0).
        k0: the position gain of the exponential CBF hdd + k1 hd + k0 h >= 0.
        k1: the velocity gain of that CBF.
        kv: the gain of the velocity CBF hd + kv h >= 0.
        margin: kept inside the position limits [rad or m] (the sampled loop overshoots slightly).
    """

    def __init__(self, n: int, q_min: Any = None, q_max: Any = None, dq_max: Any = None, k0: float = 25.0,
                 k1: float = 10.0, kv: float = 10.0, margin: float = 1e-3):
        n = whole_number("n", n)

        def full(field: str, v: Any, fill: float) -> np.ndarray:
            if v is None:
                return np.full(n, fill)
            arr = float_array(field, v)
            if arr.ndim > 1 or (arr.ndim == 1 and arr.size != n):
                raise SpecError(field, f"expected a number or {n} numbers, got {np.asarray(v).tolist()}")
            if np.any(np.isnan(arr)):
                raise SpecError(field, "entries must not be NaN (inf for no limit)")
            return np.broadcast_to(arr, (n,)).copy()
        self.q_min, self.q_max = full("q_min", q_min, -np.inf), full("q_max", q_max, np.inf)
        self.dq_max = full("dq_max", dq_max, np.inf)
        if np.any(self.q_min >= self.q_max):
            raise SpecError("q_min, q_max", "every lower joint limit must be below its upper one")
        if np.any(self.dq_max <= 0):
            raise SpecError("dq_max", "velocity limits must be > 0 (inf for none)")
        self.k0, self.k1, self.kv = positive("k0", k0), positive("k1", k1), positive("kv", kv)
        self.margin = positive("margin", margin, allow_zero=True)
        self._lo = np.nonzero(np.isfinite(self.q_min))[0]
        self._hi = np.nonzero(np.isfinite(self.q_max))[0]
        self._v = np.nonzero(np.isfinite(self.dq_max))[0]
        # the rows' joints and signs in rows_at's order (hi, lo, then each velocity limit's + and - row)
        v2 = np.repeat(self._v, 2)
        self._joint = np.concatenate([self._hi, self._lo, v2]).astype(int)
        self._sign = np.concatenate([np.ones(len(self._hi)), -np.ones(len(self._lo)),
                                     np.tile([1.0, -1.0], len(self._v))])
        self._qmax_m = self.q_max[self._hi] - self.margin       # q_max - margin, per upper row
        self._dqmax_v = self.dq_max[v2]

    @property
    def count(self) -> int:
        """The number of barrier rows (one per finite position limit, two per velocity limit)."""
        return len(self._lo) + len(self._hi) + 2 * len(self._v)

    def rows(self, ts: TaskSpace) -> tuple[np.ndarray, np.ndarray]:
        """The barrier rows G u <= h at one state.

        Args:
            ts: the task space of the state (its M^-1, bias, q, dq).

        Returns:
            ``(G, h)`` of shapes (count, n) and (count,).
        """
        return self.rows_at(ts.q, ts.dq, ts.Minv, ts.Minv @ ts.bias)

    def rows_at(self, q: np.ndarray, dq: np.ndarray, Minv: np.ndarray,
                drift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The barrier rows G u <= h of :meth:`rows` from the model's terms at one state, or at K states
        at once (leading dimensions: the same entries as one state at a time, bit for bit).

        Args:
            q: generalized coordinates (..., n).
            dq: generalized velocities (..., n).
            Minv: M(q)^-1 (..., n, n).
            drift: M^-1 (C dq + G) (..., n), so that ddq = M^-1 u - drift.

        Returns:
            ``(G, h)`` of shapes (..., count, n) and (..., count).
        """
        hi, lo, nh, nl = self._hi, self._lo, len(self._hi), len(self._lo)
        # the joints on the first axis ((n,) or (n, K)), so that one state indexes as fast as before
        qT, dqT, dT = q.T, dq.T, drift.T
        col = (slice(None),) + (None,) * (qT.ndim - 1)          # per-row constants against (rows, K)
        MT = Minv if Minv.ndim == 2 else np.moveaxis(Minv, -2, 0)
        G = MT[self._joint] * self._sign[col + (None,)]
        h = np.empty((len(self._joint),) + qT.shape[1:])
        # each entry in the order of the scalar formulas of the module docstring (the same rounding)
        h[:nh] = dT[hi] - self.k1 * dqT[hi] + self.k0 * (self._qmax_m[col] - qT[hi])
        h[nh:nh + nl] = -dT[lo] + self.k1 * dqT[lo] + self.k0 * (qT[lo] - self.q_min[lo][col] - self.margin)
        v = self._joint[nh + nl:]
        dv, dqv, cap = dT[v], dqT[v], self._dqmax_v[col]
        h[nh + nl::2] = dv[::2] + self.kv * (cap[::2] - dqv[::2])
        h[nh + nl + 1::2] = -dv[1::2] + self.kv * (cap[1::2] + dqv[1::2])
        if qT.ndim == 1:
            return G, h
        return np.moveaxis(G, 0, -2), np.moveaxis(h, 0, -1)

    def state_rows(self, nx: int) -> tuple[np.ndarray, np.ndarray]:
        """The same limits as rows S x <= b on a state x = (q, dq) of size ``nx``, one per barrier row:

            q_i <= q_max,i - margin,   -q_i <= -(q_min,i + margin),   dq_i <= dq_max,i,   -dq_i <= dq_max,i

        Args:
            nx: the state dimension 2n.

        Returns:
            ``(S, b)`` of shapes (count, nx) and (count,).
        """
        n = nx // 2
        S, b = [], []
        for i in self._hi:
            S.append(np.eye(nx)[i])
            b.append(self.q_max[i] - self.margin)
        for i in self._lo:
            S.append(-np.eye(nx)[i])
            b.append(-(self.q_min[i] + self.margin))
        for i in self._v:
            S += [np.eye(nx)[n + i], -np.eye(nx)[n + i]]
            b += [self.dq_max[i], self.dq_max[i]]
        return np.array(S).reshape(len(S), nx), np.array(b)
