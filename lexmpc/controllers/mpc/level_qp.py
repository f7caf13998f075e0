"""The QP of one MPC level, (17) for p = 1 and (18) for p >= 2 linearized, as one DPP CVXPY problem.

The SQP (lexmpc/controllers/mpc/sqp.py) linearizes around an iterate (xbar, ubar) and only changes
Parameter values. Decision variables: x = (x_1..x_N) stacked, u = (u_0..u_{N-1}) stacked, slacks
delta (next level's tasks, first step only). With h = T / N:

    min   || E x - e ||^2 + phi h ||u||^2 + || R x_N - r ||^2 + sum_j nu_j delta_j^2
    s.t.  x_{k+1} = A_k x_k + B_k u_k + c_k              (linearized ZOH-RK4 model, x_0 measured)
          G_t x_N <= h_t                                   (linearized terminal bounds, every task)
          G_h u_0 <= h_h                                   (hard first-step rows, lexmpc/controllers/rows.py)
          G_s u_0 - delta <= h_s                           (slacked first-step rows)
          u_min <= u_k <= u_max
          S x_k <= b_k,  k = 1..N                         (joint limits along the horizon, if any)

with input rates (lexmpc/controllers/rates.py) the cost adds |s_0 * u_0 - r_0|^2 (s_0 = sqrt(w / dt),
r_0 = s_0 * u_prev: |u_0 - u_prev|_W^2 / dt as Parameters, zero without a previous input) and the
constant |D u|^2 with D the differences sqrt(w / h) (u_{k+1} - u_k); the rate bounds are
lo_0 <= u_0 <= hi_0 (Parameters) and |u_{k+1} - u_k| <= r h (constant).

with ``limits=S`` from :meth:`lexmpc.limits.JointLimits.state_rows` and the Parameter b_k =
max(b, S xbar_k) (:meth:`lexmpc.controllers.mpc.level_nlp.LevelNLP.limit_bounds`); their first-step
barrier rows are among G_h.

``E``, ``e`` hold sqrt(lambda_i h) times the Gauss-Newton linearization of eta_i along the horizon for
the level's cost tasks I_p u J_p (62); ``R``, ``r`` the curvature of the terminal bounds weighted by
their multipliers, sum_l mu_l (x_N - xbar_N)^T E_l^T P_l E_l (x_N - xbar_N) (without it the SQP
cycles). The stage matrices are stacked into few block-sparse Parameters
(:class:`lexmpc.qp.BlockParameter`).
"""

from __future__ import annotations

import time
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ...exceptions import MissingExtraError, describe
from ...qp import BlockParameter, QPBackend, QPSolver, SolveOutcome, input_box
from ...qp.backend import failed
from ..rates import InputRates, StepRates
from ..rows import FirstStepRows
from .level_nlp import Linearization


class RateTerms:
    """The input-rate terms of a level QP over the stacked inputs ``u`` (either QP form): the cost
    |s_0 u_0 - r_0|^2 + |D u|^2 (``cost``), and the rate bounds added to ``constraints``.

    Attributes:
        cost: the rate cost (0 without a rate weight).
        s0: the Parameter s_0 = sqrt(w / dt), or None.
        r0: the Parameter r_0 = s_0 u_prev, or None.
        lo0: the first step's lower rate bounds (Parameter), or None.
        hi0: its upper bounds, or None.
        diff: the differences u_{k+1} - u_k as a sparse matrix, or None (N = 1).
    """

    def __init__(self, u: cp.Variable, N: int, nu: int, rates: InputRates, h: float, constraints: dict):
        u0 = u[:nu]
        self.diff = sp.kron(sp.diags([-np.ones(N - 1), np.ones(N - 1)], [0, 1], shape=(N - 1, N)), sp.eye(nu),
                            format="csr") if N > 1 else None
        self.cost: cp.Expression = cp.Constant(0.0)
        self.s0: cp.Parameter | None = None
        self.r0: cp.Parameter | None = None
        if rates.has_cost:
            self.s0, self.r0 = cp.Parameter(nu, name="s0"), cp.Parameter(nu, name="r0")
            self.cost = cp.sum_squares(cp.multiply(self.s0, u0) - self.r0)
            if self.diff is not None:
                scale = sp.diags(np.tile(np.sqrt(rates.weight / h), N - 1))
                self.cost = self.cost + cp.sum_squares((scale @ self.diff) @ u)
        self.lo0: cp.Parameter | None = None
        self.hi0: cp.Parameter | None = None
        if rates.has_bounds:
            idx = np.nonzero(rates.bounded)[0]
            self.lo0, self.hi0 = cp.Parameter(idx.size, name="lo0"), cp.Parameter(idx.size, name="hi0")
            constraints["rate_first_lo"] = u0[idx] >= self.lo0
            constraints["rate_first_hi"] = u0[idx] <= self.hi0
            if self.diff is not None:
                rows = np.nonzero(np.tile(rates.bounded, N - 1))[0]
                step = np.tile(rates.max * h, N - 1)[rows]
                D = self.diff[rows]
                constraints["rate_horizon_lo"] = D @ u >= -step
                constraints["rate_horizon_hi"] = D @ u <= step


class LevelQP:
    """The DPP QP of one level with its Parameters (see the module docstring).

    Args:
        nx: state dimension.
        nu: input dimension.
        N: intervals of the horizon.
        n_eta: the stacked dimension of the cost tasks' eta.
        n_terminal: the number of terminal bounds (every task).
        n_curv: rows of the terminal curvature R (sum of the tasks' eta dimensions).
        n_hard: hard first-step rows.
        slack_weights: nu_j of the soft rows (one each; empty below the last level).
        phi_h: phi h, the weight of |u|^2.
        u_min: lower input bounds.
        u_max: upper input bounds.
        limits: S of the joint limits along the horizon, or None.
        rates: the input rates (cost and bounds), or None (the paper's formulation).
        h: the interval of the horizon [s] (with ``rates``).
    """

    def __init__(self, nx: int, nu: int, N: int, n_eta: int, n_terminal: int, n_curv: int,
                 n_hard: int, slack_weights: np.ndarray, phi_h: float, u_min: np.ndarray, u_max: np.ndarray,
                 limits: np.ndarray | None = None, rates: InputRates | None = None, h: float = 1.0):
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
        self.A: BlockParameter | None = None
        if N > 1:
            self.A = BlockParameter(N, nx, nx, offset=1, name="A")   # A_k x_k for k >= 1 (A_0 x_0 is in c)
            dyn = self.A.param @ self.x + dyn
        cost = (cp.sum_squares(self.E.param @ self.x - self.e) + phi_h * cp.sum_squares(self.u)
                + cp.sum_squares(self.R @ xN - self.r))
        self.constraints = {"dynamics": self.x == dyn, "terminal": self.Gt @ xN <= self.ht,
                            "hard": self.Gh @ u0 <= self.hh}
        self.delta = None
        if len(slack_weights):
            self.delta = cp.Variable(len(slack_weights), name="delta")
            self.Gs = cp.Parameter((len(slack_weights), nu), name="Gs")
            self.hs = cp.Parameter(len(slack_weights), name="hs")
            self.constraints["soft"] = self.Gs @ u0 - self.delta <= self.hs
            cost = cost + cp.sum_squares(cp.multiply(np.sqrt(np.asarray(slack_weights, float)), self.delta))
        self.bl: cp.Parameter | None = None
        if limits is not None:
            self._limit_rows(limits)
        self.rates = rates
        self.s0: cp.Parameter | None = None
        self.lo0: cp.Parameter | None = None
        if rates is not None:
            cost = cost + self._rate_terms(rates, h)
        self.constraints.update(input_box(self.u, np.tile(u_min, N), np.tile(u_max, N)))
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), list(self.constraints.values()))
        self._values: list[tuple[Any, Any, bool]] = []
        self._backends: dict[tuple, QPBackend] = {}    # one per solver (path, name, settings), built on first use
        self._solution: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def _limit_rows(self, S: np.ndarray) -> None:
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

    def _rate_terms(self, rates: InputRates, h: float) -> cp.Expression:
        """The rate cost (returned) and the rate bounds (added to the constraints)."""
        terms = RateTerms(self.u, self.N, self.nu, rates, h, self.constraints)
        self.s0, self.r0, self.lo0, self.hi0 = terms.s0, terms.r0, terms.lo0, terms.hi0
        return terms.cost

    def is_dpp(self) -> bool:
        """True when the problem follows CVXPY's DPP rules (it is built once, then re-parameterized)."""
        return self.cvxpy_problem.is_dpp()

    def set(self, lin: Linearization, rows: FirstStepRows, rates: StepRates | None = None) -> None:
        """Take a linearization, the first-step rows and the step's rates for the next solve."""
        # with input rates the hard rows go in scaled to unit normals (FirstStepRows.unit_hard_rows);
        # the paper's formulation keeps them as they are (its closed loops stay those recorded)
        Gh, hh = (rows.Gh, rows.hh) if self.rates is None else rows.unit_hard_rows()
        out: list[tuple[Any, Any, bool]] = [
            (self.B, lin.B, True), (self.c, lin.c, False), (self.E, lin.E, True), (self.e, lin.e, False),
            (self.R, lin.R, False), (self.r, lin.r, False), (self.Gt, lin.Gt, False), (self.ht, lin.ht, False),
            (self.Gh, Gh, False), (self.hh, hh, False)]
        if self.A is not None:
            out.append((self.A, lin.A, True))
        if self.delta is not None:
            out += [(self.Gs, rows.Gs, False), (self.hs, rows.hs, False)]
        if self.bl is not None:
            out.append((self.bl, lin.bl, False))
        if self.rates is not None:
            if rates is None:
                raise ValueError("LevelQP.set: this level has input rates; give the step's StepRates")
            if self.s0 is not None and self.r0 is not None:
                s0 = rates.first_weight()
                out += [(self.s0, s0, False), (self.r0, s0 * (0.0 if rates.u_prev is None else rates.u_prev), False)]
            if self.lo0 is not None and self.hi0 is not None:
                lo, hi = rates.first_box_finite()
                mask = self.rates.bounded
                out += [(self.lo0, lo[mask], False), (self.hi0, hi[mask], False)]
        self._values = out

    def backend(self, solver: QPSolver) -> QPBackend:
        """The backend of this QP for ``solver`` (built on first use, then kept, one per solver)."""
        backend = self._backends.get(solver.key)
        if backend is None:
            for target, value, block in self._values:     # CVXPY compiles its map from valued Parameters
                if block:
                    target.set(value)
                else:
                    target.value = value
            # with input rates OSQP's polishing fails in about one solve of five: re-solve those tightly
            backend = solver.make_backend(self.cvxpy_problem, [self.u, self.x], list(self.constraints.values()),
                                          repolish=self.rates is not None)
            self._backends[solver.key] = backend
        return backend

    def solve(self, solver: QPSolver) -> SolveOutcome:
        """Solve with the values set, on ``solver``'s path (CVXPY, direct OSQP or generated code).

        Never raises on a failure: data that cannot be set, a failed solve, or a solution whose
        states, inputs or terminal multipliers are not finite give a failed outcome.
        """
        t0 = time.perf_counter()
        self._solution = None
        try:
            backend = self.backend(solver)
            for target, value, block in self._values:
                if block:
                    backend.set_block(target, value)
                else:
                    backend.set(target, value)
        except (MissingExtraError, KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:
            return failed("bad_data", t0, describe(exc))
        out = solver.solve(backend)
        if not out.ok:
            return out
        try:
            x, u = backend.value(self.x), backend.value(self.u)
            mu = backend.dual(self.constraints["terminal"])
            mu = np.zeros(self.Gt.shape[0]) if mu is None else np.maximum(np.asarray(mu, float), 0.0)
        except Exception as exc:
            return failed("solver_error", t0, describe(exc))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(mu))):
            return failed("non_finite", t0, "the QP's solution or terminal multipliers are not finite")
        self._solution = (x.reshape(self.N, self.nx), u.reshape(self.N, self.nu), mu)
        return out

    def solution(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last successful solve's X (N, nx) of x_1..x_N, U (N, nu), and terminal multipliers mu >= 0."""
        if self._solution is None:
            raise RuntimeError("LevelQP.solution: the last solve did not succeed")
        return self._solution
