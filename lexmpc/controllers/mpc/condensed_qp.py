"""The QP of one MPC level with the dynamics eliminated (condensed), for a dense QP solver.

:class:`lexmpc.controllers.mpc.level_qp.LevelQP` keeps the states as variables, tied by N nx
equalities. Substituting the linearized model (x_0 measured, A_0 x_0 folded into c_0)

    x_1 = B_0 u_0 + c_0,    x_{k+1} = A_k x_k + B_k u_k + c_k   (k = 1..N-1)

leaves the inputs (and the slacks) alone: x_{k+1} = Gamma_k u + g_k with the block rows

    Gamma_0 = [B_0 0 .. 0],   Gamma_k = A_k Gamma_{k-1} + [0 .. B_k .. 0],   g_0 = c_0,   g_k = A_k g_{k-1} + c_k

(Gamma lower block-triangular, Gamma_{k,j} = A_k .. A_{j+1} B_j for j <= k; block row k is x_{k+1}),
built block row by block row. The level's QP in z = (u, delta) is then

    min   |F u - f|^2 + phi h |u|^2 + |R_c u - r_c|^2 + (rate cost) + sum_j nu_j delta_j^2
    s.t.  G_t Gamma_{N-1} u <= h_t - G_t g_{N-1}                  (terminal bounds)
          G_h u_0 <= h_h,   G_s u_0 - delta <= h_s,   u_min <= u_k <= u_max
          S Gamma_k u <= b_k - S g_k,  k = 0..N-1                  (joint limits, if any)
          lo_0 <= u_0 <= hi_0,   |u_{k+1} - u_k| <= r h            (rate bounds, if any)

with F = blockdiag(E_k) Gamma, f = e - blockdiag(E_k) g, R_c = R Gamma_{N-1}, r_c = r - R g_{N-1}:
the same problem as LevelQP's, so the same solution and terminal multipliers, with N nu + n_soft
variables and no equalities (76 variables and a few active rows instead of 385 variables and 309
equalities on the case study). The hard rows are scaled to unit normals with input rates, as in
LevelQP.

Two ways to solve it:

    "dense"  the Hessian and rows formed in numpy and solved by DAQP or PROXQP directly
             (lexmpc/qp/dense.py): 1/2 z^T H z + q^T z with H = 2 (Gamma^T Q Gamma + phi h I + ...),
             q = 2 (Gamma^T (Q g - E^T e) + ...), Q_k = E_k^T E_k (+ R^T R at k = N-1).
             Gamma^T Q Gamma = sum_k Gamma_k^T Q_k Gamma_k is accumulated backwards,
             Lambda_{N-1} = Q_{N-1} Gamma_{N-1}, Lambda_k = Q_k Gamma_k + A_{k+1}^T Lambda_{k+1}, its
             block row k being B_k^T Lambda_k (O(N^2) work, not O(N^3); :class:`Condensing`);
    "cvxpy"  the DPP CVXPY problem :attr:`CondensedLevelQP.cvxpy_problem` (variables u and delta,
             dense Parameters F, f, R_c, r_c, ...) through ``problem.solve``: any CVXPY QP solver, every
             value checked.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from ...exceptions import MissingExtraError, describe
from ...qp import QPBackend, QPSolver, SolveOutcome, input_box
from ...qp.backend import failed
from ...qp.dense import DenseBackend, DenseQP
from ..rates import InputRates, StepRates
from ..rows import FirstStepRows
from .level_nlp import Linearization
from .level_qp import RateTerms


class Condensing:
    """The prediction x = Gamma u + g and the quadratic Gamma^T Q Gamma of one horizon (module
    docstring), with their work arrays kept from call to call (fresh large arrays cost page faults
    at every call: milliseconds at N = 100).

    With ``initial_state=True`` the prediction also carries d x_{k+1} / d x_0 = A_k .. A_0 in the nx
    columns after column 0 (P_k = [g_k S_k Gamma_k]), and the quadratic their products
    Gamma^T Q S: the data of a condensing prepared before the measured x_0 is known, which then enters
    linearly (the real-time iteration's feedback, :meth:`CondensedLevelQP.prepare`).

    Args:
        N: intervals of the horizon.
        nx: state dimension.
        nu: input dimension.
        initial_state: keep the sensitivity to x_0 (columns 1..nx).
    """

    def __init__(self, N: int, nx: int, nu: int, initial_state: bool = False):
        self.N, self.nx, self.nu = N, nx, nu
        #: columns before the inputs' (1, or 1 + nx with the sensitivity to x_0)
        self.lead = 1 + (nx if initial_state else 0)
        cols = self.lead + N * nu
        self._AT = np.zeros((N, nx + 1, nx + 1))        # [x_{k+1}; 1]^T = [x_k; 1]^T [A_k^T 0; c_k^T 1]
        self._AT[:, nx, nx] = 1.0
        self._PT = np.zeros((N, cols, nx + 1))          # PT_k = [P_k; e_0^T]^T
        self._PT[:, 0, nx] = 1.0
        k = np.arange(N)
        self._B_at = (k[:, None, None], (self.lead + k[:, None] * nu + np.arange(nu))[:, :, None], np.arange(nx))
        self._Y = np.zeros((2 * N + 1, nx, cols))        # Y[2k] = K_k, Y[2k+1] = Lambda_{k+1}, Y[2N] = Lambda_0
        self._IA = np.zeros((N, nx, 2 * nx))             # [I A_{k+1}^T]
        self._IA[:, :, :nx] = np.eye(nx)
        self._BL = np.zeros((N, nu, cols))

    def prediction(self, A: np.ndarray, B: np.ndarray, c: np.ndarray) -> np.ndarray:
        """P (N, nx, 1 + N nu) with x_{k+1} = P_k [1; u] = g_k + Gamma_k u (column 0: g_k); with the
        sensitivity to x_0, P (N, nx, 1 + nx + N nu) and x_{k+1} = P_k [1; x_0 - xbar_0; u].

        Built block row by block row, P_k = [A_k c_k] [P_{k-1}; e_0^T] + [0 .. B_k .. 0], on the columns
        left of B_k only (Gamma is lower block-triangular), in transposed storage so that each step is
        one product into contiguous memory.

        Args:
            A: A_k (N, nx, nx); A_0 is not used (x_0 is in c_0).
            B: B_k (N, nx, nu).
            c: c_k, stacked (N nx,).

        Returns:
            P, a view of the work arrays (valid until the next call).
        """
        N, nx, nu = self.N, self.nx, self.nu
        c = np.reshape(c, (N, nx))
        AT, PT = self._AT, self._PT
        AT[:, :nx, :nx] = np.swapaxes(A, 1, 2)
        AT[:, nx, :nx] = c
        PT[0, 0, :nx] = c[0]
        if self.lead > 1:
            PT[0, 1:self.lead, :nx] = AT[0, :nx, :nx]   # d x_1 / d x_0 = A_0
        PT[self._B_at] = np.swapaxes(B, 1, 2)
        for k in range(1, N):
            w = self.lead + k * nu                      # Gamma_{k-1} is zero right of its own block
            np.dot(PT[k - 1, :w], AT[k], out=PT[k, :w])
        return np.swapaxes(PT[:, :, :nx], 1, 2)

    def quadratic(self, A: np.ndarray, B: np.ndarray, P: np.ndarray, E: np.ndarray, e: np.ndarray,
                  R: np.ndarray, r: np.ndarray) -> np.ndarray:
        """[w W] (N nu, 1 + N nu) with sum_k |E_k x_{k+1} - e_k|^2 + |R x_N - r|^2 = u^T W u + 2 w^T u + const.

        W = Gamma^T Q Gamma and w = Gamma^T (Q g - E^T e) accumulated backwards (module docstring):
        Lambda_k = K_k + A_{k+1}^T Lambda_{k+1} with K_k = Q_k P_k - E_k^T e_k e_0^T (plus the terminal
        curvature at k = N-1), and [w W] = [B_k^T Lambda_k]_k. K_k and Lambda_{k+1} are stored next to
        each other, so that each step is one product [I A_{k+1}^T] [K_k; Lambda_{k+1}] into contiguous
        memory. (The one product M^T M of the stacked rows M = [E_k P_k - e_k e_0^T] is faster on an
        idle machine for N <= 40, but multithreaded BLAS on a busy machine was measured 50x slower.)

        Returns:
            A view of the work arrays (valid until the next call); W is symmetric up to round-off.
        """
        N, nx, nu = self.N, self.nx, self.nu
        cols = P.shape[2]
        Y, IA = self._Y, self._IA
        Et = np.swapaxes(E, 1, 2)
        K = Y[0:2 * N:2]
        np.matmul(Et @ E, P, out=K)
        K[:, :, 0] -= (Et @ e.reshape(N, -1, 1))[:, :, 0]
        RP = R @ P[-1]
        RP[:, 0] -= r
        K[-1] += R.T @ RP                                # Y[2N-1] = Lambda_N stays 0
        IA[:-1, :, nx:] = np.swapaxes(A[1:], 1, 2)
        for k in range(N - 1, -1, -1):                   # Lambda_k into Y[2k-1] (Lambda_0 into Y[2N])
            np.dot(IA[k], Y[2 * k:2 * k + 2].reshape(2 * nx, cols), out=Y[2 * k - 1 if k else 2 * N])
        Bt = np.swapaxes(B, 1, 2)                        # [w W] block rows B_k^T Lambda_k, read in place:
        np.matmul(Bt[1:], Y[1:2 * N - 1:2], out=self._BL[1:])   # Lambda_1 .. Lambda_{N-1} in Y[1], Y[3], ..
        np.matmul(Bt[0], Y[2 * N], out=self._BL[0])             # Lambda_0 in Y[2N]
        return self._BL.reshape(N * nu, cols)


@dataclass
class PreparedCondensing:
    """A condensing prepared around a trajectory from the predicted state x_ref (:meth:`CondensedLevelQP.prepare`).

    Attributes:
        x_ref: the predicted x_0 the linearization starts from.
        P: the prediction [g S Gamma] (N, nx, 1 + nx + N nu).
        H: the Hessian block of the inputs, 2 (Gamma^T Q Gamma + phi h I + rate terms).
        q: its linear term at x_0 = x_ref; q_x: its derivative in x_0.
        Ct: the terminal rows Gt Gamma_{N-1}; ct, ct_x: Gt g_{N-1} and Gt S_{N-1}.
        limits: (S Gamma, b - S g, S S_k) of the joint limits along the horizon, or None.
    """

    x_ref: np.ndarray
    P: np.ndarray
    H: np.ndarray
    q: np.ndarray
    q_x: np.ndarray
    Ct: np.ndarray
    ct: np.ndarray
    ct_x: np.ndarray
    limits: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


class CondensedLevelQP:
    """The condensed QP of one level (module docstring), with the constructor and the methods of
    :class:`lexmpc.controllers.mpc.level_qp.LevelQP` (the same arguments, the same meaning), so a
    level takes either.
    """

    def __init__(self, nx: int, nu: int, N: int, n_eta: int, n_terminal: int, n_curv: int,
                 n_hard: int, slack_weights: np.ndarray, phi_h: float, u_min: np.ndarray, u_max: np.ndarray,
                 limits: np.ndarray | None = None, rates: InputRates | None = None, h: float = 1.0):
        self.nx, self.nu, self.N = nx, nu, N
        self.phi_h, self.rates, self.S = phi_h, rates, limits
        m = N * nu
        self.u = cp.Variable(m, name="u")
        self.F = cp.Parameter((N * n_eta, m), name="F")
        self.f = cp.Parameter(N * n_eta, name="f")
        self.Rc = cp.Parameter((n_curv, m), name="Rc")
        self.rc = cp.Parameter(n_curv, name="rc")
        self.Gt = cp.Parameter((n_terminal, m), name="Gt_c")
        self.ht = cp.Parameter(n_terminal, name="ht_c")
        self.Gh = cp.Parameter((n_hard, nu), name="Gh")
        self.hh = cp.Parameter(n_hard, name="hh")
        u0 = self.u[:nu]
        cost = (cp.sum_squares(self.F @ self.u - self.f) + phi_h * cp.sum_squares(self.u)
                + cp.sum_squares(self.Rc @ self.u - self.rc))
        self.constraints: dict[str, cp.Constraint] = {"terminal": self.Gt @ self.u <= self.ht,
                                                      "hard": self.Gh @ u0 <= self.hh}
        self.slack_weights = np.asarray(slack_weights, float)
        n_soft = len(self.slack_weights)
        self.delta: cp.Variable | None = None
        if n_soft:
            self.delta = cp.Variable(n_soft, name="delta")
            self.Gs = cp.Parameter((n_soft, nu), name="Gs")
            self.hs = cp.Parameter(n_soft, name="hs")
            self.constraints["soft"] = self.Gs @ u0 - self.delta <= self.hs
            cost = cost + cp.sum_squares(cp.multiply(np.sqrt(self.slack_weights), self.delta))
        self.bl: cp.Parameter | None = None
        if limits is not None:
            self.Sc = cp.Parameter((N * limits.shape[0], m), name="Sc")
            self.bl = cp.Parameter(N * limits.shape[0], name="bl_c")
            self.constraints["limits"] = self.Sc @ self.u <= self.bl
        self.s0: cp.Parameter | None = None
        self.lo0: cp.Parameter | None = None
        self._diff: sp.csr_array | None = None
        if rates is not None:
            cost = cost + self._rate_terms(rates, h)
        self.constraints.update(input_box(self.u, np.tile(u_min, N), np.tile(u_max, N)))
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), list(self.constraints.values()))
        self._condensing = Condensing(N, nx, nu)
        self._dense = self._dense_qp(np.tile(u_min, N).astype(float), np.tile(u_max, N).astype(float), h)
        self._data: tuple[Linearization, FirstStepRows, StepRates | None] | None = None
        self._backends: dict[tuple, QPBackend] = {}
        self._solution: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._rti: Condensing | None = None
        self._prepared: PreparedCondensing | None = None

    def _rate_terms(self, rates: InputRates, h: float) -> cp.Expression:
        """The rate cost (returned) and the rate bounds (added to the constraints), as in LevelQP."""
        terms = RateTerms(self.u, self.N, self.nu, rates, h, self.constraints)
        self.s0, self.r0, self.lo0, self.hi0, self._diff = terms.s0, terms.r0, terms.lo0, terms.hi0, terms.diff
        return terms.cost

    def _dense_qp(self, lb: np.ndarray, ub: np.ndarray, h: float) -> DenseQP:
        """The dense form's arrays with their constant parts (the slack and rate blocks of H, the soft
        rows' -I, the rate rows); rows in the order terminal, hard, soft, limits, rate bounds, after
        the simple bounds on u.
        """
        N, m = self.N, self.N * self.nu
        n_soft = self.slack_weights.size
        n = m + n_soft
        H = np.zeros((n, n))
        H[:m, :m] = 2.0 * self.phi_h * np.eye(m)
        H[m:, m:] = 2.0 * np.diag(self.slack_weights)
        sizes = [("terminal", self.Gt.shape[0]), ("hard", self.Gh.shape[0]), ("soft", n_soft),
                 ("limits", 0 if self.bl is None else self.bl.shape[0])]
        rates, diff = self.rates, self._diff
        D = None
        if rates is not None and diff is not None:
            if rates.has_cost:
                H[:m, :m] += 2.0 * (diff.T @ sp.diags(np.tile(rates.weight / h, N - 1)) @ diff).toarray()
            if rates.has_bounds:
                D = diff[np.nonzero(np.tile(rates.bounded, N - 1))[0]].toarray()
                sizes.append(("rate_horizon", D.shape[0]))
        ends = np.cumsum([s for _, s in sizes])
        #: the rows of each kind in C
        self._rows = {name: slice(int(end - size), int(end)) for (name, size), end in zip(sizes, ends)}
        C = np.zeros((int(ends[-1]), n))
        lower = np.concatenate([lb, np.full(C.shape[0], -np.inf)])
        upper = np.concatenate([ub, np.full(C.shape[0], np.inf)])
        C[self._rows["soft"], m:] = -np.eye(n_soft)
        if D is not None and rates is not None:
            rr = self._rows["rate_horizon"]
            C[rr, :m] = D
            step = np.tile(rates.max * h, N - 1)[np.tile(rates.bounded, N - 1)]
            lower[m + rr.start:m + rr.stop], upper[m + rr.start:m + rr.stop] = -step, step
        variables = {self.u.id: slice(0, m)}
        if self.delta is not None:
            variables[self.delta.id] = slice(m, n)
        self._H0, self._lower0, self._upper0 = H, lower, upper
        return DenseQP(H=H.copy(), q=np.zeros(n), C=C, lower=lower.copy(), upper=upper.copy(), nb=m,
                       variables=variables, rows={self.constraints["terminal"].id: self._rows["terminal"]})

    def is_dpp(self) -> bool:
        """True when the CVXPY form follows CVXPY's DPP rules (it is built once, then re-parameterized)."""
        return self.cvxpy_problem.is_dpp()

    def set(self, lin: Linearization, rows: FirstStepRows, rates: StepRates | None = None) -> None:
        """Take a linearization, the first-step rows and the step's rates for the next solve."""
        if self.rates is not None and rates is None:
            raise ValueError("CondensedLevelQP.set: this level has input rates; give the step's StepRates")
        self._data = (lin, rows, rates)

    def _hard_rows(self, rows: FirstStepRows) -> tuple[np.ndarray, np.ndarray]:
        # with input rates the hard rows go in scaled to unit normals, as in LevelQP.set
        return (rows.Gh, rows.hh) if self.rates is None else rows.unit_hard_rows()

    def _fill_dense(self, lin: Linearization, rows: FirstStepRows, rates: StepRates | None,
                    P: np.ndarray) -> None:
        """The dense form's data at this linearization (module docstring)."""
        m = self.N * self.nu
        d = self._dense
        wW = self._condensing.quadratic(lin.A, lin.B, P, lin.E, lin.e, lin.R, lin.r)
        np.add(wW[:, 1:], wW[:, 1:].T, out=d.H[:m, :m])      # 2 W, exactly symmetric
        d.H[:m, :m] += self._H0[:m, :m]
        np.multiply(wW[:, 0], 2.0, out=d.q[:m])
        GtP = lin.Gt @ P[-1]
        limits = None
        if self.S is not None:
            SP = (self.S @ P).reshape(-1, 1 + m)
            limits = (SP[:, 1:], np.asarray(lin.bl) - SP[:, 0])
        self._fill_rows(GtP[:, 1:], lin.ht - GtP[:, 0], rows, rates, limits)

    def _fill_rows(self, Ct: np.ndarray, ct: np.ndarray, rows: FirstStepRows, rates: StepRates | None,
                   limits: tuple[np.ndarray, np.ndarray] | None) -> None:
        """The dense form's bounds and rows: the terminal rows Ct u <= ct, the first-step rows, the
        input (and first-step rate) bounds, the joint limits along the horizon (Cl u <= cl).
        """
        nu, m = self.nu, self.N * self.nu
        d, r = self._dense, self._rows
        d.lower[:m], d.upper[:m] = self._lower0[:m], self._upper0[:m]
        if rates is not None and self.rates is not None:
            s2 = self._add_first_rate_weight(d.H, rates)
            if s2 is not None and rates.u_prev is not None:
                d.q[:nu] -= 2.0 * s2 * rates.u_prev
            if self.lo0 is not None and self.hi0 is not None:
                lo, hi = rates.first_box_finite()
                mask = self.rates.bounded
                d.lower[:nu][mask] = np.maximum(d.lower[:nu][mask], lo[mask])
                d.upper[:nu][mask] = np.minimum(d.upper[:nu][mask], hi[mask])
        upper = d.upper[m:]                                  # the rows' upper bounds
        d.C[r["terminal"], :m] = Ct
        upper[r["terminal"]] = ct
        Gh, hh = self._hard_rows(rows)
        d.C[r["hard"], :nu] = Gh
        upper[r["hard"]] = hh
        if self.delta is not None:
            d.C[r["soft"], :nu] = rows.Gs
            upper[r["soft"]] = rows.hs
        if limits is not None:
            d.C[r["limits"], :m] = limits[0]
            upper[r["limits"]] = limits[1]

    def _add_first_rate_weight(self, H: np.ndarray, rates: StepRates | None) -> np.ndarray | None:
        """Add the first-step rate term 2 diag(s^2) to H's u_0 block (s: ``rates.first_weight()``);
        returns s^2, or None when the level has no such term.
        """
        if rates is None or self.rates is None or self.s0 is None:
            return None
        s2 = rates.first_weight() ** 2
        H[:self.nu, :self.nu] += np.diag(2.0 * s2)
        return s2

    # ----- the real-time iteration: condensing prepared before x_0 is measured --------------------
    def prepare(self, lin: Linearization, x_ref: np.ndarray, rates: StepRates | None = None,
                solver: QPSolver | None = None) -> None:
        """Condense the linearization ``lin``, taken around a trajectory starting at the predicted
        state ``x_ref``, keeping its sensitivity to x_0 (:class:`Condensing` with ``initial_state``):
        :meth:`solve_prepared` then embeds the measured x_0 linearly,

            q = q_ref + Q_x (x_0 - x_ref),
            terminal rows  Gt Gamma_{N-1} u <= h_t - Gt (g_{N-1} + S_{N-1} (x_0 - x_ref))

        (the same for the joint limits), which is all the feedback does besides the first-step rows
        and the solve. Every product of the condensing happens here; on the dense path of ``solver``
        the Hessian, which does not depend on x_0, is factorized here too (with the rate terms of
        ``rates``, the next step's: :meth:`lexmpc.qp.dense.DenseBackend.prepare`).
        """
        if self._rti is None:
            self._rti = Condensing(self.N, self.nx, self.nu, initial_state=True)
        lead, m = 1 + self.nx, self.N * self.nu
        P = self._rti.prediction(lin.A, lin.B, lin.c)
        wW = self._rti.quadratic(lin.A, lin.B, P, lin.E, lin.e, lin.R, lin.r)
        W = wW[:, lead:]
        GtP = lin.Gt @ P[-1]
        limits = None
        if self.S is not None:
            SP = (self.S @ P).reshape(-1, lead + m)
            limits = (SP[:, lead:].copy(), np.asarray(lin.bl) - SP[:, 0], SP[:, 1:lead].copy())
        self._prepared = PreparedCondensing(
            x_ref=np.array(x_ref, float), P=P.copy(), H=W + W.T + self._H0[:m, :m], q=2.0 * wW[:, 0],
            q_x=2.0 * wW[:, 1:lead], Ct=GtP[:, lead:].copy(), ct=GtP[:, 0].copy(), ct_x=GtP[:, 1:lead].copy(),
            limits=limits)
        if solver is not None and solver.path == "dense":
            backend = self.backend(solver)
            if isinstance(backend, DenseBackend):
                H = self._dense.H.copy()                      # the Hessian solve_prepared will form
                H[:m, :m] = self._prepared.H
                self._add_first_rate_weight(H, rates)
                backend.prepare(H)

    @property
    def prepared(self) -> bool:
        """A prepared condensing waits for :meth:`solve_prepared`."""
        return self._prepared is not None

    def solve_prepared(self, solver: QPSolver, x0: np.ndarray, ht: np.ndarray, rows: FirstStepRows,
                       rates: StepRates | None = None) -> SolveOutcome:
        """The feedback of the real-time iteration: the prepared QP (:meth:`prepare`) with the measured
        x_0, the terminal bounds' right-hand sides ``ht`` (of the linearization, with this step's
        bounds), this step's first-step rows and rates; on the dense path only. The preparation is
        used once. Never raises on a failure (as :meth:`solve`).
        """
        t0 = time.perf_counter()
        self._solution = None
        prep, self._prepared = self._prepared, None
        try:
            if prep is None:
                raise ValueError("CondensedLevelQP.solve_prepared: nothing prepared")
            if solver.path != "dense":
                raise ValueError(f"the prepared QP is solved on the dense path, not {solver.path!r}")
            backend = self.backend(solver)
            dx = x0 - prep.x_ref
            m, d = self.N * self.nu, self._dense
            d.H[:m, :m] = prep.H
            np.add(prep.q, prep.q_x @ dx, out=d.q[:m])
            limits = None
            if prep.limits is not None:
                Cl, cl, cl_x = prep.limits
                limits = (Cl, cl - cl_x @ dx)
            self._fill_rows(prep.Ct, ht - prep.ct - prep.ct_x @ dx, rows, rates, limits)
        except (MissingExtraError, KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:
            return failed("bad_data", t0, describe(exc))
        lead = 1 + self.nx
        P = prep.P
        return self._finish(solver, backend, t0, lambda u: P[:, :, 0] + P[:, :, 1:lead] @ dx + P[:, :, lead:] @ u)

    def _values(self, lin: Linearization, rows: FirstStepRows, rates: StepRates | None,
                P: np.ndarray) -> list[tuple[cp.Parameter, Any]]:
        """The CVXPY form's Parameter values at this linearization."""
        EP = (lin.E @ P).reshape(-1, P.shape[2])
        RP = lin.R @ P[-1]
        GtP = lin.Gt @ P[-1]
        Gh, hh = self._hard_rows(rows)
        out: list[tuple[cp.Parameter, Any]] = [
            (self.F, EP[:, 1:]), (self.f, lin.e - EP[:, 0]), (self.Rc, RP[:, 1:]), (self.rc, lin.r - RP[:, 0]),
            (self.Gt, GtP[:, 1:]), (self.ht, lin.ht - GtP[:, 0]), (self.Gh, Gh), (self.hh, hh)]
        if self.delta is not None:
            out += [(self.Gs, rows.Gs), (self.hs, rows.hs)]
        if self.S is not None and self.bl is not None:
            SP = (self.S @ P).reshape(-1, P.shape[2])
            out += [(self.Sc, SP[:, 1:]), (self.bl, np.asarray(lin.bl) - SP[:, 0])]
        if rates is not None and self.rates is not None:
            if self.s0 is not None and self.r0 is not None:
                s0 = rates.first_weight()
                out += [(self.s0, s0), (self.r0, s0 * (0.0 if rates.u_prev is None else rates.u_prev))]
            if self.lo0 is not None and self.hi0 is not None:
                lo, hi = rates.first_box_finite()
                mask = self.rates.bounded
                out += [(self.lo0, lo[mask]), (self.hi0, hi[mask])]
        return out

    def backend(self, solver: QPSolver) -> QPBackend:
        """The backend of this QP for ``solver`` on the dense or the cvxpy path (built on first use)."""
        backend = self._backends.get(solver.key)
        if backend is None:
            if solver.path == "dense":
                backend = solver.make_backend(self._dense, [self.u])
            elif solver.path == "cvxpy":
                variables = [self.u] if self.delta is None else [self.u, self.delta]
                backend = solver.make_backend(self.cvxpy_problem, variables, list(self.constraints.values()),
                                              repolish=self.rates is not None)     # as LevelQP's
            else:
                raise ValueError(f"the condensed QP is solved on the dense or the cvxpy path, not {solver.path!r}")
            self._backends[solver.key] = backend
        return backend

    def solve(self, solver: QPSolver) -> SolveOutcome:
        """Solve with the values set, on ``solver``'s path (dense: DAQP or PROXQP directly; cvxpy).

        Never raises on a failure: data that cannot be formed or set, a failed solve, or a solution
        whose states, inputs or terminal multipliers are not finite give a failed outcome.
        """
        t0 = time.perf_counter()
        self._solution = None
        try:
            if self._data is None:
                raise ValueError("CondensedLevelQP.solve: no data set")
            lin, rows, rates = self._data
            backend = self.backend(solver)
            # data that are not finite (a linearization near a singular state) propagate quietly: the
            # solve then fails or its solution is not finite, and either is a counted failure below
            with np.errstate(invalid="ignore", over="ignore"):
                P = self._condensing.prediction(lin.A, lin.B, lin.c)
                if solver.path == "dense":
                    self._fill_dense(lin, rows, rates, P)
                else:
                    for param, value in self._values(lin, rows, rates, P):
                        backend.set(param, value)
        except (MissingExtraError, KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:
            return failed("bad_data", t0, describe(exc))
        return self._finish(solver, backend, t0, lambda u: P[:, :, 0] + P[:, :, 1:] @ u)

    def _finish(self, solver: QPSolver, backend: QPBackend, t0: float,
                states: Callable[[np.ndarray], np.ndarray]) -> SolveOutcome:
        """Solve the data set on ``backend``; keep x_1..x_N (``states`` of u), U and mu when finite."""
        out = solver.solve(backend)
        out.time = time.perf_counter() - t0          # the condensing is part of the solve
        if not out.ok:
            return out
        try:
            u = np.asarray(backend.value(self.u), float)
            mu = backend.dual(self.constraints["terminal"])
            mu = np.zeros(self.Gt.shape[0]) if mu is None else np.maximum(np.asarray(mu, float), 0.0)
            x = states(u)
        except Exception as exc:
            return failed("solver_error", t0, describe(exc))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(mu))):
            return failed("non_finite", t0, "the QP's solution or terminal multipliers are not finite")
        self._solution = (x, u.reshape(self.N, self.nu), mu)
        return out

    def solution(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last successful solve's X (N, nx) of x_1..x_N, U (N, nu), and terminal multipliers mu >= 0."""
        if self._solution is None:
            raise RuntimeError("CondensedLevelQP.solution: the last solve did not succeed")
        return self._solution
