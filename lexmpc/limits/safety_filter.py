"""The safety filter of every controller: a law's input moved to the nearest input that keeps the rows.

    u_f = argmin |u - u_ref|^2 + w 1^T s   s.t.   D G u <= D h + s,  s >= 0,  u in U

(D = diag(1 / |G_i|): every row scaled to a unit normal). One QP, always feasible: with w
(:data:`LEAST_VIOLATION_WEIGHT`) above the multipliers of the rows it is the nearest input meeting
them (s = 0) whenever one exists within U, and otherwise the input of U that violates them least
(the rows cannot be kept within the input bounds).

The filter first solves the hard projection, min |u - u_ref|^2 s.t. D G u <= D h, u in U, with DAQP
(nu variables: an exact active set in microseconds). When DAQP finds it and its multipliers mu (of the
rows, in the cost's scale) are at most w, the pair (u, s = 0) meets the KKT conditions of the QP above,
so u is its solution; only otherwise (no input of U meets the rows, or a multiplier above w) the QP
above is solved with slacks by its solver (OSQP by default, which would be slow and fragile to certify
infeasibility of the hard projection itself).

The rows are the joint limits' barrier rows (:meth:`lexmpc.limits.JointLimits.rows`) for the PD and
nominal laws and for the fallbacks of the QP controllers, or, in the MPC, level 1's hard rows
(barrier and CLF rows) for its warm start.
"""

from __future__ import annotations

from enum import StrEnum

import cvxpy as cp
import numpy as np

from ..qp import QPBackend, QPSolver, filter_solver, input_box

#: an input that meets the rows within FILTER_TOL (1 + |h|) passes the filter unchanged
FILTER_TOL = 1e-9
#: a filtered input counts as meeting the rows within MEETS_TOL (1 + |h|)
MEETS_TOL = 1e-7
#: the weight w, per unit of violation of a row scaled to |G_i| = 1 (then its multiplier in the hard
#: projection is at most 2 |u - u_ref|: w covers input changes up to 5e3)
LEAST_VIOLATION_WEIGHT = 1e4


class FilterOutcome(StrEnum):
    """What the filter did to an input."""

    PASSED = "passed"                        #: the input met the rows: returned as it is, no solve
    FILTERED = "filtered"                    #: moved to the nearest input meeting the rows
    LEAST_VIOLATION = "least_violation"      #: no input of U meets them: the least-violating one
    FAILED = "failed"                        #: the filter's QP failed: the input returned unchanged


class SafetyFilter:
    """The least-violation projection of inputs onto rows G u <= h and the box U.

    Args:
        nu: the number of inputs.
        n_rows: the number of rows G u <= h it takes.
        u_min: lower input bounds (-inf: none).
        u_max: upper input bounds (inf: none).
        solver: its QP solver (default: :func:`lexmpc.qp.filter_solver`, its own, so that the counts
            of the controller's level solvers stay theirs).
        variable_box: the box is given at every projection (``box=``) instead of U (rate bounds
            narrow it step by step); U then only says which entries are bounded at all.
        nearest_first: solve the hard projection with DAQP first (module docstring); False sends
            every projection to ``solver``.

    Attributes:
        counts: how many inputs were filtered, least-violating, or failed.
        failures: failed projections (the QP failed, or its data or solution were not finite).
    """

    def __init__(self, nu: int, n_rows: int, u_min: np.ndarray, u_max: np.ndarray, solver: QPSolver | None = None,
                 variable_box: bool = False, nearest_first: bool = True):
        self.u_min = np.broadcast_to(np.asarray(u_min, float), (nu,)).copy()
        self.u_max = np.broadcast_to(np.asarray(u_max, float), (nu,)).copy()
        self.nearest_first = nearest_first
        #: projections asked for (:meth:`project`), and those the hard projection (DAQP) answered
        self.projections = 0
        self.nearest_solves = 0
        self.u = cp.Variable(nu, name="u")
        self.G = cp.Parameter((n_rows, nu), name="Gb")
        self.h = cp.Parameter(n_rows, name="hb")
        self.u_ref = cp.Parameter(nu, name="u_ref")
        self.s = cp.Variable(n_rows, name="s")
        cost = cp.sum_squares(self.u - self.u_ref) + LEAST_VIOLATION_WEIGHT * cp.sum(self.s)
        cons = [self.G @ self.u - self.s <= self.h, self.s >= 0]
        self.lo: cp.Parameter | None = None
        self.hi: cp.Parameter | None = None
        if variable_box:
            self.lo, self.hi = cp.Parameter(nu, name="box_lo"), cp.Parameter(nu, name="box_hi")
            cons += [self.u >= self.lo, self.u <= self.hi]
        else:
            cons += input_box(self.u, u_min, u_max).values()
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), cons)
        self.solver = solver or filter_solver()
        self._backend: QPBackend | None = None
        self.counts = {o: 0 for o in (FilterOutcome.FILTERED, FilterOutcome.LEAST_VIOLATION, FilterOutcome.FAILED)}
        self.failures = 0

    @staticmethod
    def meets(G: np.ndarray, h: np.ndarray, u: np.ndarray, tol: float = FILTER_TOL) -> bool:
        """True when G u <= h + tol (1 + |h|)."""
        return bool(np.all(G @ u <= h + tol * (1.0 + np.abs(h))))

    @staticmethod
    def meets_each(G: np.ndarray, h: np.ndarray, U: np.ndarray, tol: float = FILTER_TOL) -> np.ndarray:
        """:meth:`meets` at K inputs at once: rows G (K, r, nu), bounds h (K, r), inputs U (K, nu) ->
        (K,) booleans (False where an entry is not finite).
        """
        return np.all(np.einsum("krj,kj->kr", G, U) <= h + tol * (1.0 + np.abs(h)), axis=1)

    def project(self, G: np.ndarray, h: np.ndarray, u_ref: np.ndarray,
                box: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray | None:
        """The filtered input u_f, or None when the projection fails (counted in ``failures``).

        See :meth:`_project`.
        """
        self.projections += 1
        u = self._project(G, h, u_ref, box)
        if u is None:
            self.failures += 1
        return u

    def _project(self, G: np.ndarray, h: np.ndarray, u_ref: np.ndarray,
                 box: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray | None:
        """The filtered input u_f, or None when the QP fails.

        Every row is scaled to a unit normal first, D = diag(1 / |G_i|) (rows G_i = 0 as they are), so
        that the multipliers are at most 2 |u - u_ref| and w is an exact penalty.

        Args:
            G: rows, shape (n_rows, nu).
            h: bounds, shape (n_rows,).
            u_ref: the input to filter.
            box: (lo, hi), finite, for a filter with ``variable_box``.

        Returns:
            u_f, shape (nu,), or None.
        """
        norm = np.linalg.norm(G, axis=1)
        scale = np.where(norm > 1e-12, 1.0 / np.where(norm > 1e-12, norm, 1.0), 1.0)
        G, h = G * scale[:, None], h * scale
        values: tuple[tuple[cp.Parameter, np.ndarray], ...] = ((self.G, G), (self.h, h), (self.u_ref, u_ref))
        if self.lo is not None and self.hi is not None:
            if box is None:
                raise ValueError("SafetyFilter.project: this filter's box is given at every projection (box=)")
            values += ((self.lo, np.asarray(box[0], float)), (self.hi, np.asarray(box[1], float)))
        if not all(np.all(np.isfinite(value)) for _, value in values):
            return None
        if self.nearest_first:
            lo, hi = (self.u_min, self.u_max) if box is None else box
            u = nearest_input(G, h, u_ref, np.asarray(lo, float), np.asarray(hi, float))
            if u is not None:
                self.nearest_solves += 1
                return u
        try:
            if self._backend is None:
                for param, value in values:          # CVXPY compiles its map from valued Parameters
                    param.value = value
                self._backend = self.solver.make_backend(self.cvxpy_problem, [self.u])
            for param, value in values:
                self._backend.set(param, value)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception:
            return None
        if not self.solver.solve(self._backend).ok:
            return None
        try:
            u = np.asarray(self._backend.value(self.u), dtype=float).copy()
        except Exception:
            return None
        return u if u.shape == u_ref.shape and np.all(np.isfinite(u)) else None

    def apply(self, G: np.ndarray, h: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, FilterOutcome]:
        """``u`` made safe: unchanged when it meets the rows, else projected.

        Args:
            G: rows, shape (n_rows, nu).
            h: bounds, shape (n_rows,).
            u: the input.

        Returns:
            ``(u_f, outcome)``; u itself when the outcome is PASSED or FAILED.
        """
        if self.meets(G, h, u):
            return u, FilterOutcome.PASSED
        u_f = self.project(G, h, u)
        if u_f is None:
            outcome = FilterOutcome.FAILED
        else:
            outcome = FilterOutcome.FILTERED if self.meets(G, h, u_f, MEETS_TOL) else FilterOutcome.LEAST_VIOLATION
        self.counts[outcome] += 1
        return (u, outcome) if u_f is None else (u_f, outcome)


#: DAQP's "no bound"
_NO_BOUND = 1e30
#: DAQP's primal tolerance for the hard projection (rows scaled to unit normals)
NEAREST_PRIMAL_TOL = 1e-10


def nearest_input(G: np.ndarray, h: np.ndarray, u_ref: np.ndarray, lo: np.ndarray,
                  hi: np.ndarray) -> np.ndarray | None:
    """The hard projection argmin |u - u_ref|^2 s.t. G u <= h, lo <= u <= hi (rows G with unit normals),
    by DAQP, when it is also the least-violation QP's solution: found, its rows' multipliers mu (KKT:
    2 (u - u_ref) + G^T mu + box terms = 0) at most :data:`LEAST_VIOLATION_WEIGHT`, and met within
    :data:`MEETS_TOL`; None otherwise (no input of the box meets the rows, or DAQP did not finish).
    """
    import daqp
    nu = u_ref.size
    upper = np.concatenate([np.minimum(hi, _NO_BOUND), np.minimum(h, _NO_BOUND)])
    lower = np.concatenate([np.maximum(lo, -_NO_BOUND), np.full(h.size, -_NO_BOUND)])
    try:
        u, _, exitflag, info = daqp.solve(np.eye(nu), -u_ref, np.ascontiguousarray(G), upper, lower,
                                          np.zeros(nu + h.size, dtype=np.int32), primal_tol=NEAREST_PRIMAL_TOL)
    except Exception:
        return None
    if exitflag != 1:
        return None
    u = np.asarray(u, float)
    # DAQP's cost is 1/2 |u - u_ref|^2 + const: the filter's multipliers are twice DAQP's
    mu = 2.0 * np.abs(np.asarray(info["lam"], float)[nu:])
    if not (np.all(np.isfinite(u)) and np.all(mu <= LEAST_VIOLATION_WEIGHT)
            and SafetyFilter.meets(G, h, u, MEETS_TOL)):
        return None
    return u
