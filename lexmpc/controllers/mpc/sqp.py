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
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np

from ...qp import QPSolver
from ..base import Status
from ..rows import FirstStepRows
from .condensed_qp import CondensedLevelQP
from .level_nlp import LevelNLP
from .level_qp import LevelQP

#: the price of the soft first-step rows at u_0: sum_j nu_j max(0, G_s u_0 - h_s)_j^2
SlackCost = Callable[[np.ndarray], float]


@dataclass
class LevelSolution:
    """The outcome of one level's SQP: its input sequence, trajectory, terminal values and how it went.

    Attributes:
        U: the inputs u_0..u_{N-1}, (N, nu).
        X: their rollout x_0..x_N, (N+1, nx).
        V_terminal: V_l(x_N) of every task.
        status: CONVERGED, MAX_ITER, STALLED, PARTIAL, DEADLINE (usable), or SOLVER_FAILED.
        iterations: SQP iterations whose QP was solved.
        qp_time: time in the QP solves [s].
        step_norms: |u_qp - ubar|_inf per iteration.
        merits: the merit at each iteration's start.
        multipliers: the terminal bounds' multipliers of the last QP (for the next step's curvature).
        iterates: U after every accepted step (``keep_iterates=True``).
        solver_status: the QP solver's own status when a QP failed, else "".
        solver_reason: what the failed QP said (an exception's type and message), else "".
        qp_failures: failed QP solves (the SQP stops at the first: 0 or 1).
        restored_alpha: the alpha of a restoration towards the warm start done already (the compiled
            SQP's, lexmpc/controllers/mpc/native_sqp.py; 0: the warm start), else None.
        iterate: the SQP's last iterate where that restoration moved it (U before the move), else None.
    """

    U: np.ndarray
    X: np.ndarray
    V_terminal: np.ndarray
    status: Status
    iterations: int
    qp_time: float
    step_norms: list[float] = field(default_factory=list)
    merits: list[float] = field(default_factory=list)
    multipliers: np.ndarray | None = None
    iterates: list[np.ndarray] = field(default_factory=list)
    solver_status: str = ""
    solver_reason: str = ""
    qp_failures: int = 0
    restored_alpha: float | None = None
    iterate: np.ndarray | None = None


def lower_merit(merit: Callable[[np.ndarray, np.ndarray, float], np.ndarray], rho: float, m0: Any,
                X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """True for each trajectory (X, U) whose merit at ``rho`` is below ``m0`` (a backtracking test)."""
    return merit(X, U, rho) < m0


def solve_sqp(qp: LevelQP | CondensedLevelQP, solver: QPSolver, nlp: LevelNLP, rows: FirstStepRows, U0: np.ndarray,
              slack_cost: SlackCost, max_iter: int = 10, tol: float = 1e-5, keep_iterates: bool = False,
              curvature: bool = True, X0: np.ndarray | None = None, multipliers0: np.ndarray | None = None,
              max_backtracks: int = 8, deadline: float | None = None) -> LevelSolution:
    """The SQP loop of one level from the feasible warm start U0.

    Args:
        qp: the level's QP (sparse or condensed).
        solver: its QP solver.
        nlp: the level's nonlinear problem on this step's horizon.
        rows: the level's first-step rows at x(t).
        U0: the warm start, feasible for every constraint.
        slack_cost: prices the soft rows at u_0.
        max_iter: the iteration cap.
        tol: stop when |u_qp - ubar|_inf <= tol.
        keep_iterates: keep U after every accepted step (for figures).
        curvature: False drops the terminal-bound curvature (plain Gauss-Newton; for demonstration).
        X0: the rollout of U0 when the caller has it.
        multipliers0: terminal multipliers to start the curvature term with (the previous step's).
        max_backtracks: step lengths tried by the line search (1, 1/2, ..., 1/2^(max_backtracks-1)).
        deadline: a ``time.perf_counter()`` instant after which no new iteration starts (status
            DEADLINE; the iterate reached so far is kept).

    Returns:
        The :class:`LevelSolution`.
    """
    U = U0.copy()
    iterates = [U] if keep_iterates else []
    X = nlp.rollout(U) if X0 is None else X0
    mu = np.zeros(len(nlp.terminal_tasks)) if multipliers0 is None or not curvature else multipliers0

    def merit(X: np.ndarray, U: np.ndarray, rho: float) -> np.ndarray:
        """The l1 merit of one trajectory, or of a batch (leading dimension) of them."""
        slack = slack_cost(U[0]) if U.ndim == 2 else np.array([slack_cost(u[0]) for u in U])
        value = nlp.stage_cost(X, U) + slack + rho * np.sum(nlp.violation(X), axis=-1)
        return value if nlp.limits is None else value + rho * nlp.limit_violation(X)

    qp_time, status, solver_status, solver_reason, qp_failures = 0.0, Status.MAX_ITER, "", "", 0
    steps: list[float] = []
    merits: list[float] = []
    it, last = 0, 0.0
    for it in range(1, max_iter + 1):
        t_it = time.perf_counter()
        if deadline is not None and it > 1 and t_it + last > deadline:
            status, it = Status.DEADLINE, it - 1
            break
        qp.set(nlp.linearize(X, U, mu), rows, nlp.rates)
        out = qp.solve(solver)
        qp_time += out.time
        if not out.ok:
            status = Status.SOLVER_FAILED if it == 1 else Status.PARTIAL
            solver_status, solver_reason, qp_failures = out.status, out.reason, 1
            it -= 1
            break
        _, U_qp, mu_qp = qp.solution()
        d = U_qp - U
        step = float(np.max(np.abs(d)))
        steps.append(step)
        rho = 2.0 * max(1.0, float(np.max(mu_qp, initial=0.0)))
        m0 = merit(X, U, rho)
        merits.append(float(m0))
        if step <= tol:
            status = Status.CONVERGED
            mu = mu_qp if curvature else mu
            break
        # backtracking on the merit: the full step alone first (usually taken), then all shorter
        # step lengths 1/2, 1/4, ... in order, the first better one taken (LevelNLP.first_of)
        U_try = U + d
        X_try = nlp.rollout(U_try)
        accepted = bool(merit(X_try, U_try, rho) < m0)
        if not accepted and max_backtracks > 1:
            alphas = 0.5 ** np.arange(1, max_backtracks)
            U_b = U + alphas[:, None, None] * d
            i, X_i = nlp.first_of(U_b, partial(lower_merit, merit, rho, m0))
            if X_i is not None:
                U_try, X_try, accepted = U_b[i], X_i, True
        if accepted:
            U, X = U_try, X_try
            if keep_iterates:
                iterates.append(U)
        mu = mu_qp if curvature else mu
        last = time.perf_counter() - t_it
        if not accepted:
            status = Status.STALLED
            break
    return LevelSolution(U=U, X=X, V_terminal=nlp.terminal_values(X), status=status, iterations=it,
                         qp_time=qp_time, step_norms=steps, merits=merits, multipliers=mu, iterates=iterates,
                         solver_status=solver_status, solver_reason=solver_reason, qp_failures=qp_failures)
