"""The nonlinear problem of one MPC level, (17) for p = 1 and (18) for p >= 2, on one horizon.

With the grid t_k = t + k h (k = 0..N), x_0 = x(t) measured and X the model rollout of U:

    cost(U)  = h phi sum_{k=0}^{N-1} |u_k|^2 + h sum_{k=1}^{N} sum_{i in I_p u J_p} lambda_i |eta_i(x_k)|^2   (62)
    terminal V_l(x_N) <= Vbar_l for every task l, Vbar_l = V*_l + TERMINAL_TOL_ABS + TERMINAL_TOL_REL V*_l
    rates    + |u_0 - u_prev|_W^2 / dt + sum_k |u_{k+1} - u_k|_W^2 / h in the cost, and the rate bounds
             (with input rates, lexmpc/controllers/rates.py)
    limits   S x_k <= b, k = 1..N (joint limits along the horizon, if any)

:class:`LevelNLP` evaluates these (for one trajectory or a batch) and linearizes them around an iterate
for the level's QP (:class:`lexmpc.controllers.mpc.level_qp.LevelQP`): the ZOH-RK4 dynamics, the
Gauss-Newton cost, the terminal bounds and the curvature of the terminal bounds weighted by their
multipliers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ...model.discretization import rk4_zoh_jacobians
from ...model.system import System
from ...tasks.task import Task
from ..rates import StepRates
from .horizon import Grid, rollout, task_eta, task_eta_jacobian, terminal_values

if TYPE_CHECKING:
    from .compiled_horizon import CompiledHorizon

#: the terminal bounds V_l(x_N) <= V*_l are relaxed to V*_l + TERMINAL_TOL_ABS + TERMINAL_TOL_REL V*_l:
#: they become degenerate as V*_l -> 0 (paper-errata, "facts"); the relaxation keeps them well posed
TERMINAL_TOL_ABS = 1e-7
TERMINAL_TOL_REL = 1e-4


@dataclass
class Linearization:
    """The level's QP data at an iterate (xbar, ubar) (lexmpc/controllers/mpc/level_qp.py).

    Attributes:
        A: dPhi/dx at every stage, (N, nx, nx).
        B: dPhi/du at every stage, (N, nx, nu).
        c: the affine terms of x_{k+1} = A_k x_k + B_k u_k + c_k, stacked (A_0 x_0 included).
        E: the weighted Jacobians of the cost tasks' eta at x_1..x_N, (N, n_eta, nx).
        e: E xbar - eta, stacked: E x - e = eta + E (x - xbar).
        R: the terminal curvature sqrt(mu_l) L_l^T E_l, stacked over tasks.
        r: R xbar_N.
        Gt: the terminal bounds' gradients, one row per task.
        ht: their bounds, Gt x_N <= ht.
        bl: the joint-limit bounds b_k along the horizon, or None.
    """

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


class _Recent:
    """Values of the last few single trajectories evaluated, found again by identity.

    The SQP evaluates an accepted trial point again as the next iterate, the solution again for its
    report: the same arrays, which nothing modifies once rolled out. Keeping the arrays alongside
    their values means an id cannot be reused while it is here.
    """

    def __init__(self, size: int = 4):
        self._items: list[tuple[tuple[np.ndarray, ...], Any]] = []
        self._size = size

    def get(self, *arrays: np.ndarray) -> Any:
        for key, value in self._items:
            if all(a is b for a, b in zip(key, arrays)):
                return value
        return None

    def put(self, value: Any, *arrays: np.ndarray) -> Any:
        self._items = [(arrays, value), *self._items[: self._size - 1]]
        return value


@dataclass(frozen=True)
class NLPLayout:
    """What a level's NLP is on every horizon: its tasks' weights and, on compiled numerics, their
    places among the compiled tasks (built once per level, :meth:`build`).

    Attributes:
        offered: the compiled horizon it was built with, or None.
        compiled: the compiled horizon its NLPs use (``offered`` when it takes every task), or None (numpy).
        N: intervals of the horizon.
        h: the interval [s].
        order: the terminal tasks' places among the compiled tasks (the compiled V comes in their order).
        sqrt_w: sqrt(lambda_i h) on the rows of each cost task's eta, stacked.
        chol: L_eps of each terminal task's CLF.
    """

    offered: CompiledHorizon | None
    compiled: CompiledHorizon | None
    N: int
    h: float
    order: list[int]
    sqrt_w: np.ndarray
    chol: list[np.ndarray]

    @classmethod
    def build(cls, cost_tasks: list[Task], terminal_tasks: list[Task], N: int, h: float,
              compiled: CompiledHorizon | None) -> NLPLayout:
        """The layout of a level with these tasks on a horizon of N intervals of h; ``compiled`` is kept
        when it is that horizon's and compiles every one of the tasks.
        """
        c = compiled if compiled is not None and compiled.N == N else None
        if c is not None and not all(c.supports(t) for t in (*cost_tasks, *terminal_tasks)):
            c = None
        sqrt_w = np.concatenate([np.full(2 * t.dim, np.sqrt(t.cost_weight * h)) for t in cost_tasks]) \
            if cost_tasks else np.zeros(0)
        order: list[int] = []
        if c is not None:
            names = [t.name for t in c.tasks]
            order = [names.index(t.name) for t in terminal_tasks]
        return cls(compiled, c, N, h, order, sqrt_w, [t.clf.L_eps for t in terminal_tasks])


class LevelNLP:
    """The nonlinear level problem (17)/(18) on one horizon: cost, terminal values, linearization.

    Args:
        system: the model.
        cost_tasks: the tasks of the cost, I_p u J_p.
        terminal_tasks: the tasks with terminal bounds (every task).
        grid: the horizon's times and references.
        x0: the measured state x(t).
        phi: the input weight phi of (62).
        substeps: RK4 steps per interval of the model.
        V_bound: V*_l, the terminal values to stay below (relaxed, see the module docstring).
        limits: (S, b) of the joint limits along the horizon, or None.
        rates: the step's input rates, or None.
        compiled: the compiled model numerics of this horizon (lexmpc/controllers/mpc/compiled_horizon.py),
            or None for the numpy path; both give the same numbers to rounding.
        layout: the level's :class:`NLPLayout` for these tasks and ``compiled``, when the caller keeps
            it (built here otherwise).
    """

    def __init__(self, system: System, cost_tasks: list[Task], terminal_tasks: list[Task], grid: Grid,
                 x0: np.ndarray, phi: float, substeps: int, V_bound: np.ndarray,
                 limits: tuple[np.ndarray, np.ndarray] | None = None, rates: StepRates | None = None,
                 compiled: CompiledHorizon | None = None, layout: NLPLayout | None = None):
        self.system, self.grid, self.x0, self.substeps = system, grid, x0, substeps
        if layout is None or layout.N != grid.N or layout.h != grid.h or layout.offered is not compiled:
            layout = NLPLayout.build(cost_tasks, terminal_tasks, grid.N, grid.h, compiled)
        self.compiled = layout.compiled
        #: the terminal tasks' places among the compiled tasks (the compiled V comes in their order)
        self._order = layout.order
        self.rates = rates
        self._costs, self._terminal = _Recent(), _Recent()
        #: (S, b): joint limits S x_k <= b along the horizon (k = 1..N), or None
        self.limits = limits
        self.cost_tasks, self.terminal_tasks = cost_tasks, terminal_tasks
        self.phi_h = phi * grid.h
        self.sqrt_w = layout.sqrt_w
        self.chol = layout.chol
        self.bound_by(V_bound)

    def bound_by(self, V_star: np.ndarray) -> None:
        """Set the terminal bounds to V*_l (relaxed: V_bound = V* + tol, module docstring)."""
        #: the relaxation of each terminal bound
        self.tol = TERMINAL_TOL_ABS + TERMINAL_TOL_REL * V_star
        #: Vbar_l, the relaxed terminal bounds
        self.V_bound = V_star + self.tol

    # ----- nonlinear evaluations -------------------------------------------------------------
    def rollout(self, U: np.ndarray) -> np.ndarray:
        """X (..., N+1, nx): the model's rollout of U (..., N, nu) from x0."""
        if self.compiled is not None:
            with np.errstate(over="ignore", invalid="ignore"):
                return self.compiled.rollout(self.x0, U)
        return rollout(self.system, self.x0, U, self.grid.h, self.substeps)

    def first_of(self, U: np.ndarray, accept: Callable[[np.ndarray, np.ndarray], Any]) -> tuple[int, np.ndarray | None]:
        """(i, X_i) of the first candidate U_i of U (K, N, nu), in order, whose rollout X_i passes
        ``accept(X, U)`` (batched: one answer per trajectory); (-1, None) when none does.

        Compiled numerics roll the candidates out one at a time and stop at the first accepted (one
        rollout is compiled code, so the later ones are saved); numpy rolls them out in one batch.
        Both give the same answer.
        """
        if self.compiled is not None:
            for i, Ui in enumerate(U):
                Xi = self.rollout(Ui)
                # one trajectory as it is (not a batch of one): its costs are kept for the next iterate
                if bool(np.asarray(accept(Xi, Ui)).reshape(-1)[0]):
                    return i, Xi
            return -1, None
        X = self.rollout(U)
        ok = np.nonzero(np.asarray(accept(X, U)))[0]
        return (int(ok[0]), X[ok[0]]) if ok.size else (-1, None)

    def stage_cost(self, X: np.ndarray, U: np.ndarray) -> np.ndarray | float:
        """H sum_k phi |u_k|^2 + h sum_{k>=1} sum_i lambda_i |eta_i(x_k)|^2 over the cost tasks, plus
        the rate cost with input rates.

        X (..., N+1, nx) and U (..., N, nu): one cost per leading index (a float for one trajectory).
        """
        if X.ndim == 2:
            known = self._costs.get(X, U)
            return known if known is not None else self._costs.put(self._stage_cost(X, U), X, U)
        return self._stage_cost(X, U)

    def _stage_cost(self, X: np.ndarray, U: np.ndarray) -> np.ndarray | float:
        g = self.grid
        c = self.phi_h * np.sum(U**2, axis=(-2, -1))
        if self.rates is not None:
            c = c + self.rates.cost(U)
        if self.compiled is not None:
            ch = self.compiled
            Xs = X[None] if X.ndim == 2 else X
            eta = np.stack([ch.etas(Xk[1:], g, slice(1, None), jacobian=False)[0] for Xk in Xs])
            cost = sum(t.cost_weight * g.h * np.sum(eta[..., ch.rows[t.name]] ** 2, axis=(-2, -1))
                       for t in self.cost_tasks)
            c = c + (cost[0] if X.ndim == 2 else cost)
            return c if np.ndim(c) else float(c)
        for t in self.cost_tasks:
            eta = task_eta(self.system, t, X[..., 1:, :], g.yd[t.name][1:], g.dyd[t.name][1:])
            c = c + t.cost_weight * g.h * np.sum(eta**2, axis=(-2, -1))
        return c if np.ndim(c) else float(c)

    def limit_violation(self, X: np.ndarray) -> np.ndarray | float:
        """sum_k 1^T max(0, S x_k - b) over k = 1..N: one total per trajectory (0 without limits)."""
        if self.limits is None:
            return np.zeros(X.shape[:-2]) if X.ndim > 2 else 0.0
        S, b = self.limits
        v = np.sum(np.maximum(X[..., 1:, :] @ S.T - b, 0.0), axis=(-2, -1))
        return v if np.ndim(v) else float(v)

    def limit_bounds(self, X: np.ndarray) -> np.ndarray:
        """b_k = max(b, S xbar_k), k = 1..N, stacked: the QP's limit bounds around the iterate X."""
        if self.limits is None:
            raise ValueError("limit_bounds: this level has no joint limits")
        S, b = self.limits
        return np.maximum(X[1:] @ S.T, b).reshape(-1)

    def terminal_values(self, X: np.ndarray) -> np.ndarray:
        """V_l(x_N) of every task, (..., n_tasks)."""
        if X.ndim == 2:
            known = self._terminal.get(X)
            if known is None:
                known = self._terminal.put(self._terminal_values(X), X)
            return known.copy()
        return self._terminal_values(X)

    def know_terminal_values(self, X: np.ndarray, V: np.ndarray) -> None:
        """Keep V_l(x_N) of a trajectory X (N+1, nx) computed elsewhere by the same compiled function
        (the compiled SQP's), so that :meth:`terminal_values` and :meth:`acceptable` do not compute
        them again; X must not be modified afterwards.
        """
        self._terminal.put(np.array(V, float), X)

    def _terminal_values(self, X: np.ndarray) -> np.ndarray:
        if self.compiled is None:
            return terminal_values(self.system, self.terminal_tasks, X[..., -1, :], self.grid)
        xN = X[..., -1, :]
        order = self._order
        if xN.ndim == 1:
            return self.compiled.terminal(xN, self.grid)[order]
        return np.stack([self.compiled.terminal(x, self.grid)[order] for x in xN])

    def violation(self, X: np.ndarray) -> np.ndarray:
        """max(0, V_l(x_N) - Vbar_l) of every task."""
        return np.maximum(self.terminal_values(X) - self.V_bound, 0.0)

    def acceptable(self, X: np.ndarray) -> bool | np.ndarray:
        """The result of a level must meet its terminal bounds within twice the relaxation: the SQP
        aims at V* + tol and converges to it from either side. One answer per trajectory of X.
        """
        ok = np.all(self.violation(X) <= self.tol, axis=-1)
        return bool(ok) if np.ndim(ok) == 0 else ok

    # ----- linearization around (X, U) -------------------------------------------------------
    def linearize(self, X: np.ndarray, U: np.ndarray, multipliers: np.ndarray) -> Linearization:
        """The QP data around the iterate (X, U); ``multipliers``: the terminal bounds' mu_l >= 0."""
        sysm, g = self.system, self.grid
        if self.compiled is not None:
            Phi, A, B = self.compiled.jacobians(X[:-1], U)
        else:
            Phi, A, B = rk4_zoh_jacobians(sysm, X[:-1], U, g.h, self.substeps)
        c = Phi - np.einsum("kij,kj->ki", A, X[:-1]) - np.einsum("kij,kj->ki", B, U)
        c[0] += A[0] @ X[0]                     # x_0 is data: A_0 x_0 moves into c_0
        etas, Es = [], []
        ch = self.compiled
        if ch is not None:
            eta_all, E_all = ch.etas(X[1:], g, slice(1, None))
            eta_N_all, E_N_all = ch.etas(X[-1], g, -1)
        for t in self.cost_tasks:
            if ch is not None:
                eta, E = eta_all[:, ch.rows[t.name]], E_all[:, ch.rows[t.name]]
            else:
                eta, E = task_eta_jacobian(sysm, t, X[1:], g.yd[t.name][1:], g.dyd[t.name][1:])
            etas.append(eta)
            Es.append(E)
        eta = np.concatenate(etas, axis=1) * self.sqrt_w            # (N, n_eta)
        E = np.concatenate(Es, axis=1) * self.sqrt_w[None, :, None]  # (N, n_eta, nx)
        e = np.einsum("kij,kj->ki", E, X[1:]) - eta                 # E x - e = eta + E (x - xbar)
        xN = X[-1]
        Gt, ht, Rs = [], [], []
        for t, L, m, bound in zip(self.terminal_tasks, self.chol, multipliers, self.V_bound):
            if ch is not None:
                eta_N, E_N = eta_N_all[ch.rows[t.name]], E_N_all[ch.rows[t.name]]
            else:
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


#: the step lengths restore_feasibility tries, largest first
RESTORE_ALPHAS = (0.9, 0.75, 0.5, 0.25, 0.1, 0.03)


def restore_feasibility(problem: LevelNLP, U0: np.ndarray, U: np.ndarray,
                        alphas: tuple[float, ...] = RESTORE_ALPHAS,
                        X0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """The point U0 + alpha (U - U0) with the largest listed alpha that meets the terminal bounds.

    U0 meets every constraint, U meets the linear ones; so does every point between them, and only the
    (nonlinear) terminal bounds need checking.

    Returns:
        ``(U, X, alpha)``; alpha = 0 gives U0 back.
    """
    U_first = U0 + alphas[0] * (U - U0)             # usually enough: try it alone first
    X_first = problem.rollout(U_first)
    if problem.acceptable(X_first):
        return U_first, X_first, float(alphas[0])
    a = np.asarray(alphas[1:])[:, None, None]
    U_try = U0 + a * (U - U0)                       # the other candidates in order (LevelNLP.first_of)
    i, X_i = problem.first_of(U_try, lambda X, _: problem.acceptable(X))
    if X_i is not None:
        return U_try[i], X_i, float(alphas[1 + i])
    return U0, (problem.rollout(U0) if X0 is None else X0), 0.0
