"""One level of the lexicographic MPC, (17) for p = 1 and (18) for p >= 2, as one DPP CVXPY problem.

The SQP (lexmpc/sqp.py) linearizes around an iterate (xbar, ubar) and only changes Parameter values.
Decision variables: x = (x_1..x_N) stacked, u = (u_0..u_{N-1}) stacked, slacks delta (next level's
tasks, first step only). With h = T / N:

    min   || E x - e ||^2 + phi h ||u||^2 + || R x_N - r ||^2 + sum_j nu_j delta_j^2
    s.t.  x_{k+1} = A_k x_k + B_k u_k + c_k              (linearized ZOH-RK4 model, x_0 measured)
          G_t x_N <= h_t                                   (linearized terminal bounds, every task)
          G_h u_0 <= h_h                                   (hard first-step rows, lexmpc/rows.py)
          G_s u_0 - delta <= h_s                           (slacked first-step rows)
          u_min <= u_k <= u_max
          S x_k <= b_k,  k = 1..N                         (joint limits along the horizon, if any)

with ``limits=S`` from :meth:`lexmpc.barriers.JointLimits.state_rows` and the Parameter b_k =
max(b, S xbar_k) (lexmpc/sqp.py: LevelProblem.limit_bounds); their first-step barrier rows are among G_h.

``E``, ``e`` hold sqrt(lambda_i h) times the Gauss-Newton linearization of eta_i along the horizon for
the level's cost tasks I_p u J_p (62); ``R``, ``r`` the curvature of the terminal bounds weighted by
their multipliers, sum_l mu_l (x_N - xbar_N)^T E_l^T P_l E_l (x_N - xbar_N) (without it the SQP
cycles). The stage matrices are stacked into few block-sparse Parameters (``sparsity=``).
"""
from __future__ import annotations

import cvxpy as cp
import numpy as np
import scipy.sparse as sp


class BlockParameter:
    """A Parameter holding ``count`` blocks (a x b) on a block diagonal shifted by ``offset`` blocks."""

    def __init__(self, count: int, a: int, b: int, offset: int = 0, name: str = ""):
        nrow, ncol = count * a, count * b
        k, i, j = np.meshgrid(np.arange(count), np.arange(a), np.arange(b), indexing="ij")
        rows, cols = (k * a + i).ravel(), ((k - offset) * b + j).ravel()
        keep = (cols >= 0) & (cols < ncol)
        self.idx = (rows[keep], cols[keep])
        self.keep = keep
        self.shape = (nrow, ncol)
        self.param = cp.Parameter(self.shape, sparsity=self.idx, name=name)

    def data(self, blocks: np.ndarray) -> np.ndarray:
        """The nonzeros of ``blocks`` (count, a, b) in the Parameter's order; block k at block row k."""
        return np.ascontiguousarray(blocks).reshape(-1)[self.keep]

    def set(self, blocks: np.ndarray) -> None:
        self.param.value_sparse = sp.coo_array((self.data(blocks), self.idx), shape=self.shape)


class LevelQP:
    """The DPP QP of one level with its Parameters (see the module docstring)."""

    def __init__(self, nx: int, nu: int, N: int, n_eta: int, n_terminal: int, n_curv: int,
                 n_hard: int, n_soft: int, nu_weights, phi_h: float, u_min, u_max, limits=None):
        self.nx, self.nu, self.N = nx, nu, N
        self.x = cp.Variable(N * nx, name="x")
        self.u = cp.Variable(N * nu, name="u")
        self.B = BlockParameter(N, nx, nu, name="B")
        self.c = cp.Parameter(N * nx, name="c")
        self.E = BlockParameter(N, n_eta, nx, name="E")
        self.e = cp.Parameter(N * n_eta, name="e")
        self.R = cp.Parameter((n_curv, nx), name="R")
        self.r = cp.Parameter(n_curv, name="r")
        self.Gt = cp.Parameter((n_terminal, nx), name="Gt")
        self.ht = cp.Parameter(n_terminal, name="ht")
        self.Gh = cp.Parameter((n_hard, nu), name="Gh")
        self.hh = cp.Parameter(n_hard, name="hh")
        xN, u0 = self.x[(N - 1) * nx:], self.u[:nu]
        dyn = self.B.param @ self.u + self.c
        if N > 1:
            self.A = BlockParameter(N, nx, nx, offset=1, name="A")   # A_k x_k for k >= 1 (A_0 x_0 is in c)
            dyn = self.A.param @ self.x + dyn
        else:
            self.A = None
        cost = (cp.sum_squares(self.E.param @ self.x - self.e) + phi_h * cp.sum_squares(self.u)
                + cp.sum_squares(self.R @ xN - self.r))
        self.constraints = {"dynamics": self.x == dyn, "terminal": self.Gt @ xN <= self.ht,
                            "hard": self.Gh @ u0 <= self.hh}
        self.delta = None
        if n_soft:
            self.delta = cp.Variable(n_soft, name="delta")
            self.Gs = cp.Parameter((n_soft, nu), name="Gs")
            self.hs = cp.Parameter(n_soft, name="hs")
            self.constraints["soft"] = self.Gs @ u0 - self.delta <= self.hs
            cost = cost + cp.sum_squares(cp.multiply(np.sqrt(np.asarray(nu_weights, float)), self.delta))
        self.bl = None
        if limits is not None:
            self._limit_rows(limits)
        lo, hi = np.tile(u_min, N), np.tile(u_max, N)
        if np.isfinite(lo).any():
            self.constraints["u_min"] = self.u[np.nonzero(np.isfinite(lo))[0]] >= lo[np.isfinite(lo)]
        if np.isfinite(hi).any():
            self.constraints["u_max"] = self.u[np.nonzero(np.isfinite(hi))[0]] <= hi[np.isfinite(hi)]
        self.problem = cp.Problem(cp.Minimize(cost), list(self.constraints.values()))
        self._fast, self._used, self._last = {}, None, None      # fast solver paths, by kind

    def _limit_rows(self, S) -> None:
        """S x_k <= b_k at k = 1..N, hard, with the bounds b_k a Parameter.

        The joint limits are linear in the state, so S is a constant: only the predicted x_k (through
        the linearized dynamics) depends on the iterate. The SQP sets b_k = max(b, S xbar_k): the
        limits themselves wherever the iterate meets them, the iterate's own value where it does not,
        so the iterate is a feasible point of every QP (hard limits b alone could make it infeasible
        where the first-step rows and U cannot stop a joint in time on the model) and no QP step makes
        a violation of the linearized prediction worse.
        """
        self.bl = cp.Parameter(self.N * S.shape[0], name="bl")
        S_all = sp.kron(sp.eye(self.N), sp.csr_array(S), format="csr")
        self.constraints["limits"] = S_all @ self.x <= self.bl

    def is_dpp(self) -> bool:
        return self.problem.is_dpp()

    def _values(self, lin, rows):
        """(Parameter, value, is block-sparse) for every Parameter, from a linearization and rows."""
        out = [(self.B, lin.B, True), (self.c, lin.c, False), (self.E, lin.E, True), (self.e, lin.e, False),
               (self.R, lin.R, False), (self.r, lin.r, False), (self.Gt, lin.Gt, False), (self.ht, lin.ht, False),
               (self.Gh, rows.Gh, False), (self.hh, rows.hh, False)]
        if self.A is not None:
            out.append((self.A, lin.A, True))
        if self.delta is not None:
            out += [(self.Gs, rows.Gs, False), (self.hs, rows.hs, False)]
        if self.bl is not None:
            out.append((self.bl, lin.bl, False))
        return out

    def set(self, lin, rows) -> None:
        """Take a :class:`lexmpc.sqp.Linearization` and the first-step :class:`Rows` for the next solve."""
        self._last = self._values(lin, rows)

    def _write_parameters(self) -> None:
        for target, value, block in self._last:
            if block:
                target.set(value)
            else:
                target.value = value

    def solve(self, solver):
        """Solve with a :class:`lexmpc.qp.QPSolver`: through ``problem.solve`` (every value checked);
        with ``solver.direct`` through CVXPY's compiled map applied directly (lexmpc/direct.py); with
        ``solver.codegen`` through a CVXPYgen-generated solver (lexmpc/codegen.py)."""
        kind = "codegen" if solver.codegen else "direct" if solver.direct else None
        self._used = kind
        if kind is None:
            self._write_parameters()
            return solver.solve(self.problem, [self.u, self.x])
        fast = self._fast.get(kind)
        if fast is None:
            self._write_parameters()                  # CVXPY compiles its map from valued Parameters
            if kind == "direct":
                from .direct import DirectOSQP
                fast = DirectOSQP(self.problem, solver.settings)
            else:
                from .codegen import CodegenQP
                fast = CodegenQP(self.problem, {}, list(self.constraints.values()), solver.settings)
            self._fast[kind] = fast
        for target, value, block in self._last:
            fast.set(target.param if block else target, target.data(value) if block else value)
        return solver.solve(self.problem, [self.u, self.x], direct=fast)

    def solution(self):
        """(X (N, nx) of x_1..x_N, U (N, nu), terminal multipliers mu >= 0)."""
        if self._used is not None:
            fast = self._fast[self._used]
            x, u = fast.value(self.x), fast.value(self.u)
            mu = fast.dual(self.constraints["terminal"])
        else:
            x, u, mu = self.x.value, self.u.value, self.constraints["terminal"].dual_value
        mu = np.zeros(self.Gt.shape[0]) if mu is None else np.maximum(np.asarray(mu, float), 0.0)
        return x.reshape(self.N, self.nx), u.reshape(self.N, self.nu), mu
