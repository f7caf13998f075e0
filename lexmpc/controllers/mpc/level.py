"""One level of Algorithm 1 in one place: its QP, its NLP, its first-step rows, its slack cost and its
warm-start memory.

Level p (1-based) of a step at time t with state x(t), given the plan (U*, X*) of the level above
(the nominal rollout for p = 1):

    rows      first-step rows of p (lexmpc/controllers/rows.py): CLF rows (p = 1) or priority rows (16)
              against u*_{p-1}(t) (p >= 2), hard; the next level's CLF rows, slacked
    NLP       (17) / (18) on the horizon with the terminal bounds V_l(x_N) <= V_l(x*_N) of the plan
    warm      the plan itself (feasible by construction), or the previous step's solution of this
              level shifted by one interval when it is feasible and cheaper; with joint limits or
              rate bounds, level 1's plan has its u_0 projected onto the level's hard rows first
              (within the rate bounds; a conflict when none meets them)
    rates     with input rates (lexmpc/controllers/rates.py) the rate cost in every level's cost,
              the rate bounds hard in every level; where level 1's CLF rows cannot be met within
              the rate bounds they are relaxed to the least violation (reported, counted)
    solve     the SQP (lexmpc/controllers/mpc/sqp.py); a result that breaks a terminal bound goes back
              towards the warm start (restore_feasibility)

:meth:`MPCLevel.run` does all of it for one step and returns a typed :class:`LevelOutcome`;
:meth:`MPCLevel.build` returns the level's data (:class:`LevelData`) so that a test can inspect it,
and :meth:`MPCLevel.solve` solves it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...limits.joint_limits import JointLimits
from ...limits.safety_filter import MEETS_TOL, SafetyFilter
from ...model.discretization import rk4_zoh
from ...model.system import System
from ...qp import QPSolver
from ...tasks.hierarchy import Hierarchy
from ...tasks.taskspace import TaskSpace
from ..base import Fallback, FallbackKind, LevelReport, Status
from ..rates import InputRates, StepRates
from ..rows import ClfRowsAt, FirstStepRows, first_step_rows
from .condensed_qp import CondensedLevelQP
from .horizon import Grid, Law, rollout
from .level_nlp import LevelNLP, NLPLayout, restore_feasibility
from .level_qp import LevelQP
from .modes import SQPSettings
from .sqp import LevelSolution, solve_sqp

if TYPE_CHECKING:
    from .compiled_horizon import CompiledHorizon
    from .native_sqp import NativeLevelSQP


@dataclass
class Plan:
    """An input sequence and its model rollout: U (N, nu) and X (N+1, nx)."""

    U: np.ndarray
    X: np.ndarray


@dataclass
class LevelData:
    """What level p solves at one step: its rows, its NLP, and the warm start chosen.

    Attributes:
        rows: the first-step rows at x(t).
        nlp: the nonlinear problem on this step's horizon.
        above: the plan of the level above (its terminal values bound this level; feasible here).
        warm: the warm start (feasible for every constraint): ``above`` or the shifted solution.
        shifted: the warm start is the previous step's solution shifted by one interval.
        alternative: the shifted solution, not yet checked, left to the compiled SQP (it chooses by the
            same rule as :meth:`MPCLevel._pick_warm_start`, in C; ``warm`` is then ``above``), or None.
    """

    rows: FirstStepRows
    nlp: LevelNLP
    above: Plan
    warm: Plan
    shifted: bool = False
    alternative: Plan | None = None


@dataclass
class LevelOutcome:
    """The result of one level at one step.

    Attributes:
        report: how it went.
        plan: the level's plan (U*_p, X*_p); when it failed, the plan of the level above that stands
            (for level 1 the filtered nominal rollout), whose first input the fallback applies.
        fallback: the fallback the failure calls for, None when the level succeeded.
    """

    report: LevelReport
    plan: Plan
    fallback: Fallback | None = None


@dataclass
class _Memory:
    """What the level keeps from its last solve: U, the terminal multipliers, and when."""

    U: np.ndarray
    multipliers: np.ndarray | None
    t: float


@dataclass
class _Prepared:
    """A preparation of the real-time iteration: for which step and on which grid (its set-points), the
    terminal bounds the linearization was taken with and its right-hand sides (moved to the step's
    bounds in the feedback), and the inputs it was taken around.
    """

    t: float
    grid: Grid
    V_bound: np.ndarray
    ht: np.ndarray
    U: np.ndarray


class MPCLevel:
    """Level p of the lexicographic MPC: (17) for p = 1, (18) for p >= 2.

    Args:
        p: the level, 1-based.
        system: the model.
        hierarchy: the tasks.
        N: intervals of the horizon.
        h: the interval [s].
        phi: the input weight phi of (62).
        substeps: RK4 steps per interval of the model.
        warm_law: the law whose rollout completes a shifted warm start (the nominal law, filtered
            with joint limits).
        barriers: joint limits (their rows first among the hard rows), or None.
        shift_warm_start: try the previous step's solution shifted by one interval.
        warm_filter: projects the first input of the plan above onto the level's hard rows (level 1
            with joint limits or rate bounds: the filtered or rate-limited nominal input may break
            its CLF rows), or None.
        rates: the input rates, or None.
        compiled: the compiled model numerics of the horizon, or None (numpy).
        condensed: solve the condensed QP (:class:`CondensedLevelQP`, the dynamics eliminated) instead
            of the sparse one (:class:`LevelQP`).
    """

    def __init__(self, p: int, system: System, hierarchy: Hierarchy, N: int, h: float, phi: float,
                 substeps: int, warm_law: Law, barriers: JointLimits | None = None,
                 shift_warm_start: bool = True, warm_filter: SafetyFilter | None = None,
                 rates: InputRates | None = None, compiled: CompiledHorizon | None = None,
                 condensed: bool = False):
        self.p, self.system, self.hierarchy = p, system, hierarchy
        self.N, self.h, self.phi, self.substeps = N, h, phi, substeps
        self.warm_law, self.barriers, self.shift_warm_start = warm_law, barriers, shift_warm_start
        self.warm_filter = warm_filter
        self.rates = rates
        self.compiled = compiled
        self.cost_tasks = hierarchy.cost_tasks(p)
        self.tasks = hierarchy.tasks
        #: nu_j of the soft rows (the next level's tasks)
        self.slack_weights = np.array([t.slack_weight for t in hierarchy.soft_tasks(p)])
        self.u_min, self.u_max = system.input_bounds()
        n_bar = barriers.count if barriers is not None else 0
        #: (S, b) of the joint limits along the horizon, or None
        self.limits = barriers.state_rows(system.nx) if barriers is not None else None
        self._n_hard = n_bar + len(hierarchy.hard_tasks(p))
        #: the level's SQP compiled whole (the codegen mode, lexmpc/controllers/mpc/native_sqp.py), or None
        self.native: NativeLevelSQP | None = None
        self.condensed = condensed
        #: the level's NLP layout (its tasks' weights and compiled places), the same at every step
        self.layout = NLPLayout.build(self.cost_tasks, self.tasks, N, h, compiled)
        self.qp = self.make_qp(condensed)
        self._memory: _Memory | None = None
        self._prepared: _Prepared | None = None
        #: the rescue: SQP iterations a level goes on for from its iterate where the restoration would
        #: keep the warm start (``LexMPC(sqp_rescue=...)``; :meth:`_rescued`), 0 for none
        self.rescue = 0
        #: the compiled SQP of the rescue (``rescue`` iterations), with :attr:`native`
        self.rescue_native: NativeLevelSQP | None = None
        #: the level solves rescued so far
        self.rescues = 0

    def make_qp(self, condensed: bool = False) -> LevelQP | CondensedLevelQP:
        """A new QP of this level: the sparse :class:`LevelQP` or the :class:`CondensedLevelQP`."""
        cls = CondensedLevelQP if condensed else LevelQP
        return cls(self.system.nx, self.system.nu, self.N, sum(2 * t.dim for t in self.cost_tasks),
                   len(self.tasks), sum(2 * t.dim for t in self.tasks), self._n_hard, self.slack_weights,
                   self.phi * self.h, self.u_min, self.u_max,
                   limits=None if self.limits is None else self.limits[0], rates=self.rates, h=self.h)

    @property
    def n_hard_rows(self) -> int:
        """The number of hard first-step rows (barrier rows, then the tasks I_p)."""
        return self._n_hard

    # ----- the pieces --------------------------------------------------------------------------
    def rows(self, ts: TaskSpace | ClfRowsAt, u_above: np.ndarray) -> FirstStepRows:
        """The level's first-step rows at the task space ``ts``; ``u_above`` = u*_{p-1}(t)."""
        return first_step_rows(ts, self.hierarchy, self.p, u_above, self.barriers)

    def slack_cost(self, rows: FirstStepRows, u0: np.ndarray) -> float:
        """sum_j nu_j max(0, G_s u0 - h_s)_j^2: the price of the slacked rows at u0."""
        return float(np.sum(self.slack_weights * np.maximum(rows.Gs @ u0 - rows.hs, 0.0) ** 2))

    def nlp(self, grid: Grid, x0: np.ndarray, above: Plan, rates: StepRates | None = None) -> LevelNLP:
        """The level's NLP, with the terminal bounds of the plan ``above`` (compiled V where available)."""
        nlp = LevelNLP(self.system, self.cost_tasks, self.tasks, grid, x0, self.phi, self.substeps,
                       V_bound=np.zeros(len(self.tasks)), limits=self.limits, rates=rates, compiled=self.compiled,
                       layout=self.layout)
        nlp.bound_by(nlp.terminal_values(above.X))
        return nlp

    # ----- one step -----------------------------------------------------------------------------
    def run(self, ts: TaskSpace | ClfRowsAt, grid: Grid, x0: np.ndarray, above: Plan,
            solver: QPSolver, sqp: SQPSettings, t: float, deadline: float | None = None,
            rates: StepRates | None = None) -> LevelOutcome:
        """The level at this step: rows, warm start, SQP (the arguments of :meth:`build` and :meth:`solve`).

        Returns:
            The :class:`LevelOutcome`.
        """
        first = self._first_rows(ts, above, rates)
        if isinstance(first, LevelOutcome):
            return first
        above, rows, relaxed = first
        data = self.build(ts, grid, x0, above, rows, rates)
        outcome = self.solve(data, solver, sqp, t, deadline)
        if relaxed:
            outcome.report.rate_conflict = True
        return outcome

    def _first_rows(self, ts: TaskSpace | ClfRowsAt, above: Plan,
                    rates: StepRates | None) -> tuple[Plan, FirstStepRows, bool] | LevelOutcome:
        """The rows at x(t) and the plan above, its u_0 projected onto them when the level has a warm
        filter (``_project_warm_start``); whether the rows were relaxed; or the outcome of a conflict.
        """
        rows = self.rows(ts, above.U[0])
        if self.warm_filter is None:
            return above, rows, False
        projected = self._project_warm_start(self.warm_filter, rows, above, rates)
        if projected is None:           # the projection failed, or no input meets the barrier rows
            self.forget()
            bounded = rates is not None and rates.rates.has_bounds
            status = Status.SOLVER_FAILED if bounded else Status.BARRIER_CONFLICT
            cause = "the warm start's projection failed" if bounded else "conflicts with the joint limits"
            return LevelOutcome(LevelReport(self.p, status), above,
                                Fallback(FallbackKind.NOMINAL_INPUT, self.p, cause, filtered=self.barriers is not None))
        return projected

    # ----- the real-time iteration ----------------------------------------------------------------
    def prepare(self, grid: Grid, x_pred: np.ndarray, rates: StepRates | None = None,
                solver: QPSolver | None = None) -> bool:
        """The preparation phase of the real-time iteration, for the step at ``grid.t[0]``, before its
        state is measured: linearize the level's NLP around its last solution shifted by one interval
        and rolled out from the predicted state ``x_pred``, and condense the QP
        (:meth:`CondensedLevelQP.prepare`; on ``solver``'s dense path its Hessian is factorized too,
        with the step's ``rates``). The terminal bounds are not known yet (they come from the
        plan above at the next step); the linearization's right-hand sides are kept and moved to them
        in :meth:`feedback`.

        Returns:
            True when prepared; False without a last solution one interval before, on the sparse QP, or
            when the linearization is not finite (the next step then runs the regular SQP).
        """
        self._prepared = None
        if not isinstance(self.qp, CondensedLevelQP) or self._memory is None:
            return False
        plan = self._shifted(x_pred, grid, rates)
        if plan is None:
            return False
        nlp = LevelNLP(self.system, self.cost_tasks, self.tasks, grid, x_pred, self.phi, self.substeps,
                       V_bound=np.zeros(len(self.tasks)), limits=self.limits, rates=rates, compiled=self.compiled,
                       layout=self.layout)
        mu = self._memory.multipliers
        lin = nlp.linearize(plan.X, plan.U, np.zeros(len(self.tasks)) if mu is None else mu)
        if not all(np.all(np.isfinite(a)) for a in (lin.A, lin.B, lin.c, lin.E, lin.e, lin.R, lin.Gt, lin.ht)):
            return False
        self.qp.prepare(lin, x_pred, rates, solver)
        self._prepared = _Prepared(float(grid.t[0]), grid, nlp.V_bound, lin.ht, plan.U)
        return True

    def feedback(self, ts: TaskSpace | ClfRowsAt, grid: Grid, x0: np.ndarray, above: Plan,
                 solver: QPSolver, sqp: SQPSettings, t: float, deadline: float | None = None,
                 rates: StepRates | None = None) -> LevelOutcome:
        """The feedback phase of the real-time iteration: the measured x(t), this step's first-step rows
        and terminal bounds into the prepared QP, one solve, the rollout of its inputs from x(t); a
        result that breaks a terminal bound goes back towards the plan above (feasible), as in
        :meth:`solve`. Without a preparation for t on this step's set-points (the references may have
        changed since), or when the prepared QP fails (counted in the report's ``qp_failures``), the
        level runs :meth:`run` instead. The arguments are :meth:`run`'s.

        Returns:
            The :class:`LevelOutcome` (``report.prepared`` says which).
        """
        prep, self._prepared = self._prepared, None
        if (prep is None or abs(prep.t - t) > 1e-9 or not isinstance(self.qp, CondensedLevelQP)
                or not prep.grid.same_setpoints(grid)):      # other references: the linearization is stale
            return self.run(ts, grid, x0, above, solver, sqp, t, deadline, rates)
        first = self._first_rows(ts, above, rates)
        if isinstance(first, LevelOutcome):
            return first
        above, rows, relaxed = first
        nlp = self.nlp(grid, x0, above, rates)
        out = self.qp.solve_prepared(solver, x0, prep.ht - prep.V_bound + nlp.V_bound, rows, rates)
        if not out.ok:
            outcome = self.run(ts, grid, x0, above, solver, sqp, t, deadline, rates)
            outcome.report.qp_failures += 1
            return outcome
        _, U, mu = self.qp.solution()
        X = nlp.rollout(U)
        sol = LevelSolution(U=U, X=X, V_terminal=nlp.terminal_values(X), status=Status.MAX_ITER, iterations=1,
                            qp_time=out.time, step_norms=[float(np.max(np.abs(U - prep.U)))], multipliers=mu)
        outcome = self._conclude(sol, LevelData(rows, nlp, above, above), t)
        outcome.report.prepared = True
        outcome.report.rate_conflict = relaxed
        return outcome

    def build(self, ts: TaskSpace | ClfRowsAt, grid: Grid, x0: np.ndarray, above: Plan,
              rows: FirstStepRows | None = None, rates: StepRates | None = None) -> LevelData:
        """The level's data at this step: rows, NLP and the warm start.

        Args:
            ts: the task space at (t, x(t)).
            grid: the horizon.
            x0: x(t).
            above: the plan of the level above (the nominal rollout for level 1), feasible here.
            rows: the rows, when the caller has them already.
            rates: the step's input rates, or None.

        Returns:
            The :class:`LevelData`.
        """
        rows = self.rows(ts, above.U[0]) if rows is None else rows
        nlp = self.nlp(grid, x0, above, rates)
        if self._native_for(nlp):                # the compiled SQP picks the warm start itself
            return LevelData(rows, nlp, above, above, alternative=self._shifted(x0, grid, nlp.rates))
        warm, shifted = self._pick_warm_start(above, nlp, rows, x0, grid)
        return LevelData(rows, nlp, above, warm, shifted)

    def _native_for(self, nlp: LevelNLP) -> bool:
        """The level's compiled SQP solves this NLP (it is on the SQP's compiled horizon)."""
        return self.native is not None and nlp.compiled is self.native.compiled

    def solve(self, data: LevelData, solver: QPSolver, sqp: SQPSettings, t: float,
              deadline: float | None = None) -> LevelOutcome:
        """The SQP from the warm start; on failure the fallback it calls for (the memory is dropped).

        Args:
            data: from :meth:`build`.
            solver: the QP solver.
            sqp: the SQP settings of the mode.
            t: the step's time (remembered with the solution for the next shifted warm start).
            deadline: a ``time.perf_counter()`` instant after which no new SQP iteration starts.

        Returns:
            The :class:`LevelOutcome`.
        """
        rows, nlp, warm = data.rows, data.nlp, data.warm
        mu0 = None if self._memory is None else self._memory.multipliers
        if self.native is not None and self._native_for(nlp):
            alt = data.alternative
            sol = self.native.solve(nlp, rows, warm.U, warm.X, mu0, deadline,
                                    alternative=None if alt is None else (alt.U, alt.X))
            if alt is not None and self.native.took_alternative:
                data.warm, data.shifted = alt, True
        else:
            sol = solve_sqp(self.qp, solver, nlp, rows, warm.U, lambda u0: self.slack_cost(rows, u0), sqp.max_iter,
                            sqp.tol, X0=warm.X, multipliers0=mu0, max_backtracks=sqp.max_backtracks,
                            deadline=deadline)
        if self.rescue and sol.status.usable:
            sol = self._rescued(sol, data, solver, sqp, deadline)
        return self._conclude(sol, data, t)

    def _rescued(self, sol: LevelSolution, data: LevelData, solver: QPSolver, sqp: SQPSettings,
                 deadline: float | None) -> LevelSolution:
        """The rescue of a result the restoration would replace by the warm start (alpha = 0: its
        iterate breaks a terminal bound all along the segment from the warm start): the SQP goes on
        from that iterate (this step's own, which met the QP's constraints as every iterate does),
        with its multipliers, for :attr:`rescue` more iterations, the warm start still the
        restoration's anchor (:meth:`_conclude`). Other results are returned as they are (restored
        already on the Python loop).
        """
        nlp, rows, warm = data.nlp, data.rows, data.warm
        if sol.restored_alpha is None and not nlp.acceptable(sol.X):     # the Python loop: restore here
            iterate, X_it = sol.U, sol.X
            U, X, alpha = restore_feasibility(nlp, warm.U, sol.U, X0=warm.X)
            if alpha > 0.0:
                sol.U, sol.X, sol.restored_alpha = U, X, alpha
                return sol
        elif sol.restored_alpha == 0.0 and sol.iterate is not None:          # restored to the warm start in C
            iterate = sol.iterate
            X_it = self._rollout(nlp.x0, iterate)
        else:
            return sol
        if self.rescue_native is not None and self._native_for(nlp):
            more = self.rescue_native.solve(nlp, rows, warm.U, warm.X, sol.multipliers, deadline,
                                            start=(iterate, X_it))
        else:
            more = solve_sqp(self.qp, solver, nlp, rows, iterate, lambda u0: self.slack_cost(rows, u0), self.rescue,
                             sqp.tol, X0=X_it, multipliers0=sol.multipliers, max_backtracks=sqp.max_backtracks,
                             deadline=deadline)
        if not more.status.usable:
            return sol if sol.restored_alpha is not None else \
                LevelSolution(U=warm.U, X=warm.X, V_terminal=nlp.terminal_values(warm.X), status=sol.status,
                              iterations=sol.iterations, qp_time=sol.qp_time, step_norms=sol.step_norms,
                              merits=sol.merits, multipliers=sol.multipliers, restored_alpha=0.0)
        more.iterations += sol.iterations
        more.qp_time += sol.qp_time
        more.step_norms = [*sol.step_norms, *more.step_norms]
        more.merits = [*sol.merits, *more.merits]
        self.rescues += 1
        return more

    def _conclude(self, sol: LevelSolution, data: LevelData, t: float) -> LevelOutcome:
        """The outcome of a solve: the fallback of a failure (the memory dropped), else the solution,
        moved back towards the warm start when it breaks a terminal bound, and remembered.
        """
        rows, nlp, warm = data.rows, data.nlp, data.warm
        if not sol.status.usable:
            self.forget()
            cause = f"failed ({sol.status.value}: {sol.solver_status})" if sol.solver_status else "failed"
            kind = FallbackKind.NOMINAL_INPUT if self.p == 1 else FallbackKind.PREVIOUS_LEVEL
            report = LevelReport(self.p, sol.status, sol.iterations, sol.solver_status, sol.solver_reason,
                                 sol.qp_failures, step_norms=tuple(sol.step_norms), merits=tuple(sol.merits),
                                 qp_time=sol.qp_time)
            filtered = self.p == 1 and self.barriers is not None      # the nominal input is the filtered one
            return LevelOutcome(report, data.above, Fallback(kind, self.p, cause, filtered))
        alpha = sol.restored_alpha                       # the compiled SQP restores in C
        if alpha is None and not nlp.acceptable(sol.X):
            # back along the segment to the feasible warm start until the terminal bounds hold
            sol.U, sol.X, alpha = restore_feasibility(nlp, warm.U, sol.U, X0=warm.X)
        if alpha == 0.0:
            sol.status = Status.WARM_START
        report = self._report(sol, rows, nlp, alpha)
        self._memory = _Memory(sol.U, sol.multipliers, t)
        return LevelOutcome(report, Plan(sol.U, sol.X))

    def forget(self) -> None:
        """Drop the memory of the last solve (a step that did not solve this level leaves it stale)."""
        self._memory = None
        self._prepared = None

    @property
    def last_solution(self) -> tuple[np.ndarray, np.ndarray | None] | None:
        """(U, terminal multipliers) of the level's last successful solve, or None (for analysis)."""
        return None if self._memory is None else (self._memory.U.copy(), self._memory.multipliers)

    # ----- helpers ------------------------------------------------------------------------------
    def _project_warm_start(self, warm_filter: SafetyFilter, rows: FirstStepRows, plan: Plan,
                            rates: StepRates | None) -> tuple[Plan, FirstStepRows, bool] | None:
        """``plan`` with u_0 moved to the nearest input meeting the level's hard rows, U and the rate
        bounds; the rows (relaxed where no input meets them within the rate bounds); whether they were
        relaxed. None when the projection failed, or (joint limits without rate bounds) when no input
        meets the rows (a conflict).

        The nominal rollout's filter keeps the barrier rows at every step and its rate limiter the
        rate bounds, but its u_0 may break the CLF rows of level 1; the SQP needs a warm start meeting
        all first-step rows (its iterates are convex combinations of points that meet them, so they
        hold at every iterate). With rate bounds the rows are relaxed to the least violation, h_h :=
        max(h_h, G_h u_0): rate bounds are physical, the top task's decrease gives way.
        """
        if SafetyFilter.meets(rows.Gh, rows.hh, plan.U[0]):
            return plan, rows, False
        bounded = rates is not None and rates.rates.has_bounds
        box = rates.first_box_finite() if bounded and rates is not None else None
        u0 = warm_filter.project(rows.Gh, rows.hh, plan.U[0], box=box)
        if u0 is None:
            return None
        relaxed = False
        if not SafetyFilter.meets(rows.Gh, rows.hh, u0, MEETS_TOL):
            if not bounded:
                return None
            hh = np.maximum(rows.hh, rows.Gh @ u0) + MEETS_TOL * (1.0 + np.abs(rows.hh))
            rows, relaxed = FirstStepRows(rows.Gh, hh, rows.Gs, rows.hs), True
        U = np.vstack([u0[None, :], plan.U[1:]])
        if bounded and rates is not None:
            U = rates.limit(U, start=1)
        return Plan(U, self._rollout(plan.X[0], U)), rows, relaxed

    def _rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """The model's rollout of U (N, nu) from x0 (compiled when available)."""
        if self.compiled is not None and self.compiled.N == U.shape[0]:
            with np.errstate(over="ignore", invalid="ignore"):
                return self.compiled.rollout(x0, U)
        return rollout(self.system, x0, U, self.h, self.substeps)

    def _report(self, sol: LevelSolution, rows: FirstStepRows, nlp: LevelNLP, alpha: float | None) -> LevelReport:
        u0 = sol.U[0]
        return LevelReport(self.p, sol.status, sol.iterations, sol.solver_status, sol.solver_reason, sol.qp_failures,
                           u0=u0.copy(), hard_residual=rows.hard_residual(u0),
                           soft_residuals=rows.soft_residuals(u0),
                           terminal_margin=nlp.V_bound - nlp.terminal_values(sol.X),
                           step_norms=tuple(sol.step_norms), merits=tuple(sol.merits), restored_alpha=alpha,
                           qp_time=sol.qp_time)

    def _shifted(self, x0: np.ndarray, grid: Grid,
                 rates: StepRates | None = None) -> Plan | None:
        """The previous step's U of this level shifted by one interval, the nominal input appended
        (within the rate bounds), and its rollout (when exactly one interval has passed since that step).
        """
        memory = self._memory
        if memory is None or not self.shift_warm_start or abs(grid.t[0] - memory.t - self.h) > 1e-9:
            return None
        c = self.compiled
        if c is not None and c.has_shift and c.N == self.N and self.warm_law == c.kappa and \
                (rates is None or not rates.rates.has_bounds):
            with np.errstate(over="ignore", invalid="ignore"):
                shifted = c.shifted(x0, memory.U[1:], grid)        # one call; None near a singularity
            if shifted is not None:
                return Plan(*shifted)
        if self.compiled is not None and self.compiled.N == self.N:
            # x_0 .. x_{N-1} do not depend on the last input: roll the whole horizon once
            X = self._rollout(x0, np.vstack([memory.U[1:], memory.U[-1:]]))[:-1]
        else:
            X = rollout(self.system, x0, memory.U[1:], self.h, self.substeps)      # x_0 .. x_{N-1}
        tail = self.warm_law(grid.t[-2], X[-1], grid.setpoint(-2))
        U = np.vstack([memory.U[1:], tail[None, :]])
        if rates is not None and rates.rates.has_bounds:
            U = rates.limit(U, start=U.shape[0] - 1)
        if self.native is not None:          # the compiled SQP's levels: the last interval compiled too
            return Plan(U, self._rollout(x0, U))
        x_N = rk4_zoh(self.system, X[-1], U[-1], self.h, self.substeps)
        return Plan(U, np.vstack([X, x_N[None, :]]))

    def _pick_warm_start(self, feasible: Plan, nlp: LevelNLP, rows: FirstStepRows, x0: np.ndarray,
                         grid: Grid) -> tuple[Plan, bool]:
        """The feasible plan, or the shifted previous solution if it is feasible and cheaper."""
        shifted = self._shifted(x0, grid, nlp.rates)
        if shifted is None:
            return feasible, False
        u0 = shifted.U[0]
        if np.any(rows.Gh @ u0 > rows.hh) or np.any(u0 < self.u_min) or np.any(u0 > self.u_max):
            return feasible, False
        if nlp.rates is not None and not nlp.rates.meets(shifted.U, tol=0.0):
            return feasible, False
        if np.max(nlp.violation(shifted.X), initial=0.0) > 0.0:
            return feasible, False
        if nlp.limit_violation(shifted.X) > nlp.limit_violation(feasible.X) + 1e-12:
            return feasible, False
        cost_shift = nlp.stage_cost(shifted.X, shifted.U) + self.slack_cost(rows, u0)
        cost_feas = nlp.stage_cost(feasible.X, feasible.U) + self.slack_cost(rows, feasible.U[0])
        return (shifted, True) if cost_shift < cost_feas else (feasible, False)
