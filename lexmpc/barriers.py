"""Joint position and velocity limits as control-barrier-function rows, linear in u at the current state.

Position limit q_i <= q_max,i with h = q_max,i - margin - q_i (relative degree two), exponential CBF:

    hdd + k1 hd + k0 h >= 0   <=>   e_i^T M^-1 u <= e_i^T M^-1 (C dq + G) - k1 dq_i + k0 (q_max,i - margin - q_i)

and likewise for q_i >= q_min,i; velocity limit |dq_i| <= dq_max,i with h = dq_max,i - dq_i (relative
degree one): hd + kv h >= 0. The rows enter every level of the pointwise CLF-QP as hard rows above
all tasks (the highest priority). The conditions hold in continuous time; the control is held over a
period, so a small ``margin`` (default 1e-3 rad) keeps the sampled closed loop inside the true limit.
"""
from __future__ import annotations

import numpy as np

from .errors import SpecError
from .validate import positive


class JointLimits:
    """q_min <= q <= q_max and |dq| <= dq_max (infinite entries: no limit)."""

    def __init__(self, n: int, q_min=None, q_max=None, dq_max=None, k0: float = 25.0, k1: float = 10.0,
                 kv: float = 10.0, margin: float = 1e-3):
        full = lambda v, fill: np.full(n, fill) if v is None else np.broadcast_to(np.asarray(v, float), (n,)).copy()
        self.q_min, self.q_max, self.dq_max = full(q_min, -np.inf), full(q_max, np.inf), full(dq_max, np.inf)
        if np.any(self.q_min >= self.q_max):
            raise SpecError("q_min, q_max", "every lower joint limit must be below its upper one")
        if np.any(self.dq_max <= 0):
            raise SpecError("dq_max", "velocity limits must be > 0 (inf for none)")
        self.k0, self.k1, self.kv = positive("k0", k0), positive("k1", k1), positive("kv", kv)
        self.margin = positive("margin", margin, allow_zero=True)
        self._lo = np.nonzero(np.isfinite(self.q_min))[0]
        self._hi = np.nonzero(np.isfinite(self.q_max))[0]
        self._v = np.nonzero(np.isfinite(self.dq_max))[0]

    @property
    def count(self) -> int:
        return len(self._lo) + len(self._hi) + 2 * len(self._v)

    def rows(self, ts) -> tuple[np.ndarray, np.ndarray]:
        """(G, h) with G u <= h, at the task space ``ts`` (its M^-1, bias, q, dq)."""
        Minv, bias, q, dq = ts.Minv, ts.bias, ts.q, ts.dq
        drift = Minv @ bias                                  # ddq = M^-1 u - M^-1 (C dq + G)
        G, h = [], []
        for i in self._hi:
            G.append(Minv[i])
            h.append(drift[i] - self.k1 * dq[i] + self.k0 * (self.q_max[i] - self.margin - q[i]))
        for i in self._lo:
            G.append(-Minv[i])
            h.append(-drift[i] + self.k1 * dq[i] + self.k0 * (q[i] - self.q_min[i] - self.margin))
        for i in self._v:
            G += [Minv[i], -Minv[i]]
            h += [drift[i] + self.kv * (self.dq_max[i] - dq[i]), -drift[i] + self.kv * (self.dq_max[i] + dq[i])]
        return np.array(G).reshape(len(G), len(q)), np.array(h)
