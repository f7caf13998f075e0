"""Joint position and velocity limits as control-barrier-function rows, linear in u at the current state.

Position limit q_i <= q_max,i with h = q_max,i - margin - q_i (relative degree two), exponential CBF:

    hdd + k1 hd + k0 h >= 0   <=>   e_i^T M^-1 u <= e_i^T M^-1 (C dq + G) - k1 dq_i + k0 (q_max,i - margin - q_i)

and likewise for q_i >= q_min,i; velocity limit |dq_i| <= dq_max,i with h = dq_max,i - dq_i (relative
degree one): hd + kv h >= 0. The rows enter every level of the pointwise CLF-QP as hard rows above
all tasks (the highest priority). The conditions hold in continuous time; the control is held over a
period, so a small ``margin`` (default 1e-3 rad) keeps the sampled closed loop inside the true limit.

Along an MPC horizon the same limits are linear in the predicted states x_k = (q_k, dq_k):
``state_rows`` gives S x_k <= b (q_k <= q_max - margin, -q_k <= -(q_min + margin), |dq_k| <= dq_max),
in the same order as ``rows``. :class:`SafetyFilter` is the projection onto the barrier rows and the
input bounds, :class:`BarrierFilter` applies it to a law's input (lexmpc/nominal.py, lexmpc/mpc.py).
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np

from .errors import SpecError
from .validate import positive

#: an input that meets the barrier rows within FILTER_TOL (1 + |h|) passes the filter unchanged
FILTER_TOL = 1e-9
#: the weight w of the least-violation filter, per unit of violation of a row scaled to |G_i| = 1
#: (then its multiplier in the hard filter is at most 2 |u - u_ref|: w covers input changes up to 5e3)
LEAST_VIOLATION_WEIGHT = 1e4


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

    def state_rows(self, nx: int) -> tuple[np.ndarray, np.ndarray]:
        """(S, b) with S x <= b for a state x = (q, dq) of size ``nx``, one row per barrier row:

            q_i <= q_max,i - margin,   -q_i <= -(q_min,i + margin),   dq_i <= dq_max,i,   -dq_i <= dq_max,i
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


def _input_bounds(u, u_min, u_max) -> list:
    lo, hi = np.isfinite(u_min), np.isfinite(u_max)
    cons = []
    if lo.any():
        cons.append(u[np.nonzero(lo)[0]] >= u_min[lo])
    if hi.any():
        cons.append(u[np.nonzero(hi)[0]] <= u_max[hi])
    return cons


class SafetyFilter:
    """min |u - u_ref|^2 s.t. G u <= h and U: the input closest to u_ref that keeps the limits.

    ``slack_weight`` w > 0 gives the least-violation filter instead, feasible whenever U is not empty:

        min |u - u_ref|^2 + w 1^T s   s.t.   G u <= h + s,  s >= 0,  u in U

    (an exact penalty: s = 0 whenever the hard filter is feasible and w exceeds its multipliers).
    """

    def __init__(self, nu: int, n_rows: int, u_min, u_max, slack_weight: float = 0.0):
        self.u = cp.Variable(nu, name="u")
        self.G = cp.Parameter((n_rows, nu), name="Gb")
        self.h = cp.Parameter(n_rows, name="hb")
        self.u_ref = cp.Parameter(nu, name="u_ref")
        cost = cp.sum_squares(self.u - self.u_ref)
        if slack_weight > 0:
            self.s = cp.Variable(n_rows, name="s")
            cons = [self.G @ self.u - self.s <= self.h, self.s >= 0]
            cost = cost + slack_weight * cp.sum(self.s)
        else:
            cons = [self.G @ self.u <= self.h]
        self.problem = cp.Problem(cp.Minimize(cost), cons + _input_bounds(self.u, u_min, u_max))
        self._direct = None

    def project(self, G, h, u_ref, solver):
        """The filtered input, or None when the solve fails (``solver``: a :class:`lexmpc.qp.QPSolver`;
        with ``solver.direct`` through CVXPY's compiled map, lexmpc/direct.py). Every row is scaled to
        a unit normal first, D = diag(1 / |G_i|) (rows G_i = 0 as they are), so that the multipliers
        are at most 2 |u - u_ref| and w is an exact penalty (same solution for the hard filter)."""
        norm = np.linalg.norm(G, axis=1)
        scale = np.where(norm > 1e-12, 1.0 / np.where(norm > 1e-12, norm, 1.0), 1.0)
        G, h = G * scale[:, None], h * scale
        self.G.value, self.h.value, self.u_ref.value = G, h, u_ref
        if not solver.direct:
            return self.u.value.copy() if solver.solve(self.problem, [self.u]).ok else None
        if self._direct is None:
            from .direct import DirectOSQP
            self._direct = DirectOSQP(self.problem, solver.settings)
        for par in (self.G, self.h, self.u_ref):
            self._direct.set(par, par.value)
        return self._direct.value(self.u).copy() if solver.solve(self.problem, direct=self._direct).ok else None


class BarrierFilter:
    """A law's input made safe: u -> the input nearest to it that meets the barrier rows and U.

        u_f = argmin |u - u_ref|^2 + w 1^T s   s.t.   D G u <= D h + s,  s >= 0,  u in U

    (D = diag(1 / |G_i|): every row scaled to a unit normal), one QP, always feasible: with w
    (:data:`LEAST_VIOLATION_WEIGHT`) above the multipliers of the rows it is the nearest input meeting
    them (s = 0, "filtered") whenever one exists within U, and otherwise the input of U that violates
    them least ("least_violation": the limits cannot be kept within the input bounds). Solving the
    hard projection first would need OSQP to certify infeasibility, slow and fragile with the strict
    certificates lexmpc uses (lexmpc/qp.py).

    ``__call__(ts, u)`` returns ``(u_f, note)``: ``note`` is None when u already met the rows (within
    :data:`FILTER_TOL`; no solve, u returned as it is), else "filtered", "least_violation", or
    "failed" (the solve failed; u returned unchanged). ``counts`` tallies the notes.
    """

    def __init__(self, limits: JointLimits, nu: int, u_min, u_max, solver=None):
        from .qp import QPSolver
        self.limits = limits
        self.solver = solver or QPSolver("OSQP", direct=True)
        self.qp = SafetyFilter(nu, limits.count, u_min, u_max, slack_weight=LEAST_VIOLATION_WEIGHT)
        self.counts = {"filtered": 0, "least_violation": 0, "failed": 0}

    @staticmethod
    def meets(G, h, u, tol: float = FILTER_TOL) -> bool:
        return bool(np.all(G @ u <= h + tol * (1.0 + np.abs(h))))

    def __call__(self, ts, u):
        G, h = self.limits.rows(ts)
        if self.meets(G, h, u):
            return u, None
        u_f = self.qp.project(G, h, u, self.solver)
        note = "failed" if u_f is None else "filtered" if self.meets(G, h, u_f, 1e-7) else "least_violation"
        self.counts[note] += 1
        return (u, note) if u_f is None else (u_f, note)
