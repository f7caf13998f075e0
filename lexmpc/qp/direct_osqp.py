"""A fast path for DPP problems: apply CVXPY's compiled parameter map ourselves and update OSQP in place.

``problem.solve`` validates every Parameter assignment, re-applies the DPP map through several
reductions, re-interfaces the solver and unpacks the solution on every call (several milliseconds on
an MPC level). CVXPY compiles the map once: the problem data of the solver's standard form

    min 1/2 z^T P z + q^T z   s.t.   A_eq z = b_eq,  F z <= g          (z: CVXPY's stacked variable)

are affine in the stacked parameter vector theta, through sparse tensors with a fixed sparsity pattern.
:class:`DirectOSQP` takes those tensors from ``problem.get_problem_data`` once, and per solve computes
theta from plain arrays (no validation), P, q, A, l, u by sparse products, updates one persistent OSQP
workspace in place (same pattern, so no symbolic re-factorization), warm-starts it from its previous
solution, and reads variables and multipliers back by offset. ``problem.solve`` stays the simple,
checked path (:class:`lexmpc.qp.backend.CvxpyBackend`); the tests check that both give the same
solutions.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import cvxpy as cp
import numpy as np
import osqp
import scipy.sparse as sp
from cvxpy.reductions.cvx_attr2constr import CvxAttr2Constr

from ..exceptions import SolverError, describe
from .backend import SolveOutcome, failed
from .block_parameter import BlockParameter

_SOLVED = {"solved"}


class DirectOSQP:
    """One DPP problem solved by OSQP through CVXPY's compiled parameter map (a :class:`QPBackend`).

    Args:
        problem: the DPP problem; its Parameters must have values (CVXPY builds the map from them).
        settings: OSQP's settings.
    """

    def __init__(self, problem: cp.Problem, settings: dict | None = None):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY", category=RuntimeWarning)
            data, chain, inverse = problem.get_problem_data(cp.OSQP)
        pp = data[cp.settings.PARAM_PROB]
        self.n = pp.x.size
        # parameter id -> (column, size) in theta; sparse Parameters are replaced by their nonzeros
        attr = next((r for r in chain.reductions if isinstance(r, CvxAttr2Constr)), None)
        reduced = {orig.id: red.id for orig, red in attr._parameters.items()} if attr else {}
        self.theta_size = pp.total_param_size + 1
        self.slots = {}
        for param in problem.parameters():
            pid = reduced.get(param.id, param.id)
            self.slots[param.id] = (pp.param_id_to_col[pid], pp.param_id_to_size[pid])
        self.const_col = pp.param_id_to_col[-1] if -1 in pp.param_id_to_col else pp.total_param_size
        # the tensors with the pattern of every entry any parameter can touch
        pp.reduced_A.cache(keep_zeros=True)
        pp.reduced_P.cache(keep_zeros=True)
        self.TA = sp.csr_array(pp.reduced_A.reduced_mat)
        A_idx, A_ptr, A_shape = pp.reduced_A.problem_data_index
        self.TP = sp.csr_array(pp.reduced_P.reduced_mat)
        P_idx, P_ptr, P_shape = pp.reduced_P.problem_data_index
        self.Tq = sp.csr_array(pp.q)                                   # (n + 1) x theta: [q; offset]
        n, m_eq = self.n, pp.cone_dims.zero
        self.m = A_shape[0]
        # split the stuffed [AF | bg] columns into the matrix part and the offset column
        self.A_cut = A_ptr[n]
        self.A_pattern = (A_idx[:A_ptr[n]], A_ptr[:n + 1])
        self.b_rows = A_idx[A_ptr[n]:A_ptr[n + 1]]
        # OSQP rows: equalities as they are, inequalities AF z + bg >= 0 as -AF z <= bg
        self.sign = np.where(A_idx[:A_ptr[n]] < m_eq, 1.0, -1.0)
        self.m_eq = m_eq
        # P is stored full and symmetric: keep the upper triangle for OSQP
        P_rows = P_idx[:P_ptr[n]]
        P_cols = np.repeat(np.arange(n), np.diff(P_ptr[:n + 1]))
        self.P_upper = np.nonzero(P_rows <= P_cols)[0]
        P_up = sp.csc_array((np.ones(self.P_upper.size), (P_rows[self.P_upper], P_cols[self.P_upper])),
                            shape=(n, n))
        self.P_pattern = (P_up.indices, P_up.indptr)
        # map from the kept entries in the order of our data to CSC order of P_up
        order = np.lexsort((P_rows[self.P_upper], P_cols[self.P_upper]))
        self.P_upper = self.P_upper[order]
        # read-back offsets
        self.var_slots = {v.id: (pp.var_id_to_col[v.id], v.size) for v in problem.variables()}
        cons_map = inverse[0].cons_id_map if hasattr(inverse[0], "cons_id_map") else {}
        offsets, eq_off, in_off = {}, 0, m_eq
        for c in pp.constraints:
            if type(c).__name__ == "Zero":
                offsets[c.id] = (eq_off, c.size)
                eq_off += c.size
            else:
                offsets[c.id] = (in_off, c.size)
                in_off += c.size
        self.cons_slots = {orig: offsets[new] for orig, new in cons_map.items() if new in offsets}
        self.settings = dict(settings or {})
        self.solver: Any = None             # the OSQP workspace, set up at the first solve
        self.theta = np.zeros(self.theta_size)
        self.theta[self.const_col] = 1.0
        self.z: np.ndarray | None = None
        self.y: np.ndarray | None = None
        self.repolished = 0            # solves whose polishing failed and were re-solved tightly

    def set(self, param: cp.Parameter, value: Any) -> None:
        """Write a parameter's value into theta (F-order, as CVXPY flattens; sparse: its nonzeros)."""
        col, size = self.slots[param.id]
        self.theta[col:col + size] = np.ravel(value, order="F") if np.ndim(value) > 1 else value

    def set_block(self, block: BlockParameter, blocks: np.ndarray) -> None:
        """Write a block-sparse Parameter's nonzeros into theta."""
        self.set(block.param, block.data(blocks))

    def _data(self):
        a = self.TA @ self.theta
        Ax = a[:self.A_cut] * self.sign
        b = np.zeros(self.m)
        b[self.b_rows] = a[self.A_cut:]
        l = np.concatenate([-b[:self.m_eq], np.full(self.m - self.m_eq, -np.inf)])
        u = np.concatenate([-b[:self.m_eq], b[self.m_eq:]])
        Px = (self.TP @ self.theta)[self.P_upper]
        qd = self.Tq @ self.theta
        return Px, qd[:self.n], Ax, l, u

    def solve(self) -> SolveOutcome:
        """Apply the map, update OSQP in place, warm-start it from its last solution and solve.

        Never raises on a failure (any exception, non-finite data or solution is a failed outcome);
        raises ``KeyboardInterrupt`` when OSQP reports that Ctrl-C interrupted it.
        """
        t0 = time.perf_counter()
        try:
            return self._solve(t0)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:
            self.z = self.y = None
            return failed("solver_error", t0, describe(exc))

    def _solve(self, t0: float) -> SolveOutcome:
        Px, q, Ax, l, u = self._data()
        if not (np.all(np.isfinite(Px)) and np.all(np.isfinite(q)) and np.all(np.isfinite(Ax))
                and not np.any(np.isnan(l)) and not np.any(np.isnan(u))):
            self.z = self.y = None
            return failed("non_finite_data", t0, "the QP data are not finite")
        if self.solver is None:
            P = sp.csc_matrix((Px, *self.P_pattern), shape=(self.n, self.n))
            A = sp.csc_matrix((Ax, *self.A_pattern), shape=(self.m, self.n))
            self.solver = osqp.OSQP()
            self.solver.setup(P, q, A, l, u, verbose=False, **self.settings)
        else:
            self.solver.update(q=q, l=l, u=u, Px=Px, Ax=Ax)
            if self.z is not None:
                self.solver.warm_start(x=self.z, y=self.y)
        res = self.solver.solve(raise_error=False)
        if res.info.status in _SOLVED and res.info.status_polish != 1 and self.settings.get("polishing"):
            # polishing failed: the answer is only as exact as eps; solve again tightly from it
            self.solver.update_settings(eps_abs=1e-8, eps_rel=1e-8)
            self.solver.warm_start(x=res.x, y=res.y)
            res = self.solver.solve(raise_error=False)
            self.solver.update_settings(eps_abs=self.settings.get("eps_abs", 1e-3),
                                        eps_rel=self.settings.get("eps_rel", 1e-3))
            self.repolished += 1
        status = str(res.info.status)
        if status == "interrupted":
            self.z = self.y = None
            raise KeyboardInterrupt("the QP solve was interrupted")
        if status not in _SOLVED:
            self.z = self.y = None
            return failed(status.replace(" ", "_"), t0, f"OSQP: {status}")
        if not (np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.y))):
            self.z = self.y = None
            return failed("non_finite", t0, "OSQP returned a non-finite solution")
        self.z, self.y = res.x, res.y
        return SolveOutcome(True, "optimal", time.perf_counter() - t0)

    def value(self, var: cp.Variable) -> np.ndarray:
        """A variable's value, by offset into OSQP's solution."""
        if self.z is None:
            raise SolverError("DirectOSQP.value: no successful solve to read")
        col, size = self.var_slots[var.id]
        return self.z[col:col + size]

    def dual(self, constraint) -> np.ndarray:
        """The multiplier of a constraint of the original problem (>= 0 for <= constraints)."""
        if self.y is None:
            raise SolverError("DirectOSQP.dual: no successful solve to read")
        off, size = self.cons_slots[constraint.id]
        return self.y[off:off + size]
