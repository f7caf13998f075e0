"""The SQP outer loop of one MPC level: linearize around the iterate, set Parameters, solve, line search.

Iterate z = (xbar, ubar) with xbar the model rollout of ubar (always dynamically consistent). Each
iteration linearizes the ZOH-RK4 dynamics, eta_i along the horizon (Gauss-Newton cost) and the
terminal bounds V_l(x_N) <= Vbar_l at xbar, adds the terminal curvature with the last multipliers,
solves the level QP and globalizes by backtracking on the l1 merit function

    merit(u) = cost(u) + rho * sum_l max(0, V_l(x_N(u)) - Vbar_l)

with rho >= 2 max(mu_l, 1). With joint limits along the horizon (S x_k <= b, k = 1..N) the QP keeps
S x_k <= max(b, S xbar_k) and the merit adds rho sum_k 1^T max(0, S x_k(u) - b). Because the
first-step rows and the input bounds are linear in u and every trial point is a convex combination of
two points satisfying them, they hold at every iterate; only the terminal bounds are nonlinear. Stops
when the QP step |u_qp - ubar|_inf <= ``tol``, when no step decreases the merit, or after ``max_iter``
iterations. The step norm is the stationarity measure reported (it is zero exactly at a KKT point of
the level's NLP, the cost gradient being exact).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .discretize import rk4_zoh_jacobians
from .horizon import rollout, task_eta, task_eta_jacobian, terminal_values

#: the terminal bounds V_l(x_N) <= V*_l are relaxed to V*_l + TERMINAL_TOL_ABS + TERMINAL_TOL_REL V*_l:
#: they become degenerate as V*_l -> 0 (paper-errata, "facts"); the relaxation keeps them well posed
TERMINAL_TOL_ABS = 1e-7
TERMINAL_TOL_REL = 1e-4


@dataclass
class Linearization:
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    E: np.ndarray
    e: np.ndarray
    R: np.ndarray
    r: np.ndarray
    Gt: np.ndarray
    ht: np.ndarray
    bl: np.ndarray | None = None      # joint-limit bounds along the horizon (with limits)


@dataclass
class LevelSolution:
    """The outcome of one level: its input sequence, trajectory, terminal values and how it went."""

    U: np.ndarray
    X: np.ndarray
    V_terminal: np.ndarray
    status: str
    iterations: int
    qp_time: float
    step_norms: list = field(default_factory=list)
    merits: list = field(default_factory=list)
    mu: np.ndarray | None = None
    iterates: list = field(default_factory=list)     # U after every iteration (keep_iterates=True)


class LevelProblem:
    """The nonlinear level problem (17)/(18) on a horizon: cost, terminal values, linearization."""

    def __init__(self, system, cost_tasks, terminal_tasks, grid, x0, phi, substeps, V_bound, limits=None):
        self.system, self.grid, self.x0, self.substeps = system, grid, x0, substeps
        #: (S, b): joint limits S x_k <= b along the horizon (k = 1..N), or None
        self.limits = limits
        self.cost_tasks, self.terminal_tasks = cost_tasks, terminal_tasks
        self.phi_h = phi * grid.h
        self.sqrt_w = np.concatenate([np.full(2 * t.dim, np.sqrt(t.weight * grid.h)) for t in cost_tasks])
        self.tol = TERMINAL_TOL_ABS + TERMINAL_TOL_REL * V_bound
        self.V_bound = V_bound + self.tol
        self.chol = [t.clf.L_eps for t in terminal_tasks]

    # ----- nonlinear evaluations -------------------------------------------------------------
    def rollout(self, U):
        return rollout(self.system, self.x0, U, self.grid.h, self.substeps)

    def stage_cost(self, X, U):
        """h sum_k phi |u_k|^2 + h sum_{k>=1} sum_i lambda_i |eta_i(x_k)|^2 over the cost tasks.

        X (..., N+1, nx) and U (..., N, nu): one cost per leading index (a float for one trajectory).
        """
        g = self.grid
        c = self.phi_h * np.sum(U**2, axis=(-2, -1))
        for t in self.cost_tasks:
            eta = task_eta(self.system, t, X[..., 1:, :], g.yd[t.name][1:], g.dyd[t.name][1:])
            c = c + t.weight * g.h * np.sum(eta**2, axis=(-2, -1))
        return c if np.ndim(c) else float(c)

    def limit_violation(self, X):
        """sum_k 1^T max(0, S x_k - b) over k = 1..N: one total per trajectory (0 without limits)."""
        if self.limits is None:
            return np.zeros(X.shape[:-2]) if X.ndim > 2 else 0.0
        S, b = self.limits
        v = np.sum(np.maximum(X[..., 1:, :] @ S.T - b, 0.0), axis=(-2, -1))
        return v if np.ndim(v) else float(v)

    def limit_bounds(self, X) -> np.ndarray:
        """b_k = max(b, S xbar_k), k = 1..N, stacked: the QP's limit bounds around the iterate X."""
        S, b = self.limits
        return np.maximum(X[1:] @ S.T, b).reshape(-1)

    def terminal_values(self, X) -> np.ndarray:
        return terminal_values(self.system, self.terminal_tasks, X[..., -1, :], self.grid)

    def violation(self, X) -> np.ndarray:
        return np.maximum(self.terminal_values(X) - self.V_bound, 0.0)

    def acceptable(self, X):
        """The result of a level must meet its terminal bounds within twice the relaxation: the SQP
        aims at V* + tol and converges to it from either side. One answer per trajectory of X."""
        ok = np.all(self.violation(X) <= self.tol, axis=-1)
        return bool(ok) if np.ndim(ok) == 0 else ok

    # ----- linearization around (X, U) -------------------------------------------------------
    def linearize(self, X, U, mu) -> Linearization:
        sysm, g = self.system, self.grid
        Phi, A, B = rk4_zoh_jacobians(sysm, X[:-1], U, g.h, self.substeps)
        c = Phi - np.einsum("kij,kj->ki", A, X[:-1]) - np.einsum("kij,kj->ki", B, U)
        c[0] += A[0] @ X[0]                     # x_0 is data: A_0 x_0 moves into c_0
        etas, Es = [], []
        for t in self.cost_tasks:
            eta, E = task_eta_jacobian(sysm, t, X[1:], g.yd[t.name][1:], g.dyd[t.name][1:])
            etas.append(eta)
            Es.append(E)
        eta = np.concatenate(etas, axis=1) * self.sqrt_w            # (N, n_eta)
        E = np.concatenate(Es, axis=1) * self.sqrt_w[None, :, None]  # (N, n_eta, nx)
        e = np.einsum("kij,kj->ki", E, X[1:]) - eta                 # E x - e = eta + E (x - xbar)
        xN = X[-1]
        Gt, ht, Rs = [], [], []
        for t, L, m, bound in zip(self.terminal_tasks, self.chol, mu, self.V_bound):
            eta_N, E_N = task_eta_jacobian(sysm, t, xN, g.yd[t.name][-1], g.dyd[t.name][-1])
            V = float(t.clf.V(eta_N))
            grad = 2.0 * E_N.T @ (t.clf.P_eps @ eta_N)
            Gt.append(grad)
            ht.append(bound - V + grad @ xN)
            Rs.append(np.sqrt(m) * (L.T @ E_N))                      # mu (x-xbar)^T E^T P E (x-xbar)
        R = np.vstack(Rs)
        return Linearization(A=A, B=B, c=c.reshape(-1), E=E, e=e.reshape(-1), R=R, r=R @ xN,
                             Gt=np.array(Gt), ht=np.array(ht),
                             bl=None if self.limits is None else self.limit_bounds(X))


def restore_feasibility(problem: LevelProblem, U0, U, alphas=(0.9, 0.75, 0.5, 0.25, 0.1, 0.03), X0=None):
    """The point U0 + alpha (U - U0) with the largest listed alpha that meets the terminal bounds.

    U0 meets every constraint, U meets the linear ones; so does every point between them, and only the
    (nonlinear) terminal bounds need checking. Returns ``(U, X, alpha)``; alpha = 0 gives U0 back.
    """
    U_first = U0 + alphas[0] * (U - U0)             # usually enough: try it alone first
    X_first = problem.rollout(U_first)
    if problem.acceptable(X_first):
        return U_first, X_first, float(alphas[0])
    a = np.asarray(alphas[1:])[:, None, None]
    U_try = U0 + a * (U - U0)                       # the other candidates at once, one batched rollout
    X_try = problem.rollout(U_try)
    ok = np.nonzero(problem.acceptable(X_try))[0]
    if ok.size:
        return U_try[ok[0]], X_try[ok[0]], float(alphas[1 + ok[0]])
    return U0, (problem.rollout(U0) if X0 is None else X0), 0.0


def solve_level(qp, solver, problem: LevelProblem, rows, U0, slack_cost, max_iter: int = 10,
                tol: float = 1e-5, keep_iterates: bool = False, curvature: bool = True, X0=None,
                mu0=None, max_backtracks: int = 8, deadline: float | None = None) -> LevelSolution:
    """The SQP loop from the feasible warm start U0; ``slack_cost(u0)`` prices the soft rows.

    ``X0``: the rollout of U0 when the caller has it; ``mu0``: terminal multipliers to start the
    curvature term with (the previous control step's); ``deadline``: a ``time.perf_counter()`` instant
    after which no new iteration starts (status ``"deadline"``; the iterate reached so far is kept).
    ``curvature=False`` drops the terminal-bound curvature (plain Gauss-Newton; for demonstration).
    """
    U = U0.copy()
    iterates = [U] if keep_iterates else []
    X = problem.rollout(U) if X0 is None else X0
    mu = np.zeros(len(problem.terminal_tasks)) if mu0 is None or not curvature else mu0

    def merit(X, U, rho):
        """The l1 merit of one trajectory, or of a batch (leading dimension) of them."""
        slack = slack_cost(U[0]) if U.ndim == 2 else np.array([slack_cost(u[0]) for u in U])
        merit = problem.stage_cost(X, U) + slack + rho * np.sum(problem.violation(X), axis=-1)
        return merit if problem.limits is None else merit + rho * problem.limit_violation(X)

    qp_time, status, steps, merits = 0.0, "max_iter", [], []
    it, last = 0, 0.0
    for it in range(1, max_iter + 1):
        t_it = time.perf_counter()
        if deadline is not None and it > 1 and t_it + last > deadline:
            status, it = "deadline", it - 1
            break
        qp.set(problem.linearize(X, U, mu), rows)
        out = qp.solve(solver)
        qp_time += out.time
        if not out.ok:
            status = out.status if it == 1 else "ok_partial"
            it -= 1
            break
        _, U_qp, mu_qp = qp.solution()
        d = U_qp - U
        step = float(np.max(np.abs(d)))
        steps.append(step)
        rho = 2.0 * max(1.0, float(np.max(mu_qp, initial=0.0)))
        m0 = merit(X, U, rho)
        merits.append(m0)
        if step <= tol:
            status = "converged"
            mu = mu_qp if curvature else mu
            break
        # backtracking on the merit: the full step alone first (usually taken), then all shorter
        # step lengths 1/2, 1/4, ... together in one batched rollout
        def ok(X_try, U_try):
            return merit(X_try, U_try, rho) < m0
        U_try = U + d
        X_try = problem.rollout(U_try)
        accepted = bool(ok(X_try, U_try))
        if not accepted and max_backtracks > 1:
            alphas = 0.5 ** np.arange(1, max_backtracks)
            U_b = U + alphas[:, None, None] * d
            X_b = problem.rollout(U_b)
            better = np.nonzero(ok(X_b, U_b))[0]
            if better.size:
                U_try, X_try, accepted = U_b[better[0]], X_b[better[0]], True
        if accepted:
            U, X = U_try, X_try
            if keep_iterates:
                iterates.append(U)
        mu = mu_qp if curvature else mu
        last = time.perf_counter() - t_it
        if not accepted:
            status = "stalled"
            break
    return LevelSolution(U=U, X=X, V_terminal=problem.terminal_values(X), status=status,
                         iterations=it, qp_time=qp_time, step_norms=steps, merits=merits, mu=mu,
                         iterates=iterates)
