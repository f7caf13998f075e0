"""Algorithm 1: hierarchical model predictive task-priority control with CLFs (the paper's method).

At time t with state x(t):
  1. roll the nominal law kappa out over [t, t+T] with the model's own discretization: X*_0, U*_0,
     and V*_{l,0} = V_l(x*_0(t+T)) for every task l;
  2. solve level 1, (17): hard CLF rows of level-1 tasks, slacked CLF rows of level-2 tasks at the
     first step, V_l(x(t+T)) <= V*_{l,0} for every task; warm start U*_0 (feasible by construction);
  3. for p = 2..k-1 solve (18): priority rows (16) of every task in levels 1..p against u*_{p-1}(t),
     slacked rows of level p+1, V_l(x(t+T)) <= V*_{l,p-1}; warm start U*_{p-1} (feasible);
  4. apply u*_{k-1}(t).

Warm starts: besides the feasible one above, the previous control step's solution of the same level,
shifted by one interval, is tried when it is feasible and has the lower merit. Fallbacks (logged in
the StepResult and counted): a failed level p >= 2 keeps u*_{p-1}; a failed level 1 uses the nominal
input kappa(x(t)). A level whose final iterate violates a terminal bound also falls back to its warm
start, or to the point nearest the SQP's result on the segment between them that meets them
(sqp.restore_feasibility). Every level's problem is built once.

Joint limits (``barriers``, a :class:`lexmpc.barriers.JointLimits`; docs/mpc.md, section 6): their
first-step barrier rows G_b u_0 <= h_b come first among the hard rows of every level, and along the
horizon S x_k <= b (k = 1..N) enter every level as hard rows, relaxed to the iterate's own values
where it breaks them (lexmpc/level.py: LevelQP._limit_rows). The nominal rollout of step 1 passes
each nominal input through the safety filter (lexmpc/barriers.py: BarrierFilter), and level 1's warm
start u_0 is projected onto its hard rows (barrier and CLF rows, input bounds); when no input meets
them all, level 1 conflicts with the limits: the step reports it (status "barrier_conflict", counted
as a failure, ``info["barrier_conflict"]``) and applies the filtered nominal input.
"""
from __future__ import annotations

import time

import numpy as np

from .barriers import LEAST_VIOLATION_WEIGHT, BarrierFilter, SafetyFilter
from .controller import Controller, StepResult
from .discretize import rk4_zoh
from .errors import SpecError
from .horizon import Grid, nominal_rollout, rollout, terminal_values
from .level import LevelQP
from .codegen import CODEGEN_OSQP
from .nominal import MinNormLaw
from .qp import CONVERGED_OSQP, REALTIME_OSQP, REFERENCE_SETTINGS, QPSolver
from .rows import first_step_rows, hard_tasks, n_levels_solved, soft_tasks
from .sqp import LevelProblem, restore_feasibility, solve_level
from .taskspace import TaskSpace
from .validate import positive

#: SQP outcomes that give a usable level solution ("warm_start": the SQP's last iterate broke a terminal
#: bound beyond tolerance and no point between it and the warm start met them, so the level returns
#: its feasible warm start)
SUCCESS = {"converged", "max_iter", "stalled", "ok_partial", "warm_start", "deadline"}
#: the modes and what they set (docs/realtime.md): SQP cap and step tolerance, backtracking steps,
#: the default solver and its settings, and whether OSQP is driven through the direct path
#: (lexmpc/direct.py) or a generated solver (lexmpc/codegen.py)
MODES = {
    "default": dict(max_iter=10, tol=1e-4, max_backtracks=8, solver="OSQP", direct=False),
    "realtime": dict(max_iter=2, tol=1e-3, max_backtracks=4, solver="OSQP", direct=True,
                     settings=REALTIME_OSQP),
    "converged": dict(max_iter=100, tol=1e-6, max_backtracks=8, solver="OSQP", direct=True,
                      settings=CONVERGED_OSQP),
    "reference": dict(max_iter=100, tol=1e-9, max_backtracks=8, solver="CLARABEL", direct=False),
    "codegen": dict(max_iter=2, tol=1e-3, max_backtracks=4, solver="OSQP", direct=False, codegen=True,
                    settings=CODEGEN_OSQP),
}


class LexMPC(Controller):
    """The lexicographic CLF-MPC of Algorithm 1.

    Parameters: ``horizon`` T [s], ``intervals`` N (h = T / N), ``phi`` (62), ``solver`` by name,
    ``sqp_iterations`` and ``sqp_tol`` (the SQP's cap and step tolerance), ``model_substeps`` (RK4
    steps per interval of the model and the nominal rollout), ``mode`` (one of :data:`MODES`:
    ``"default"``, ``"realtime"``, ``"converged"``, ``"reference"``, ``"codegen"``; docs/realtime.md),
    ``settings`` (the QP solver's, overriding the mode's), ``shift_warm_start``, ``direct`` (force the
    direct OSQP path on or off), ``deadline`` (a per-step time budget [s]) and ``barriers`` (joint
    limits, a :class:`lexmpc.barriers.JointLimits`, hard at the first step of every level and along
    the horizon; not in the ``codegen`` mode).
    """

    name = "mpc"

    def __init__(self, system, hierarchy, horizon: float = 0.5, intervals: int = 25, phi: float = 0.1,
                 solver: str | None = None, sqp_iterations: int | None = None, sqp_tol: float | None = None,
                 model_substeps: int = 1, mode: str = "default", settings: dict | None = None,
                 shift_warm_start: bool = True, direct: bool | None = None, deadline: float | None = None,
                 barriers=None):
        if mode not in MODES:
            raise SpecError("mode", f"unknown {mode!r}; valid modes: {', '.join(MODES)}")
        #: joint limits (lexmpc/barriers.py), or None
        self.barriers = barriers if barriers is not None and barriers.count else None
        if self.barriers is not None and MODES[mode].get("codegen"):
            raise SpecError("barriers", "the codegen mode does not take joint limits (its generated solvers "
                                        "have no barrier rows); use mode 'realtime', the same SQP on the "
                                        "direct OSQP path")
        if int(intervals) != intervals or intervals < 1:
            raise SpecError("intervals", f"must be a whole number >= 1, got {intervals!r}")
        if int(model_substeps) != model_substeps or model_substeps < 1:
            raise SpecError("model_substeps", f"must be a whole number >= 1, got {model_substeps!r}")
        self.system, self.hierarchy = system, hierarchy
        self.T, self.N = positive("horizon", horizon), int(intervals)
        self.h = self.T / self.N
        self.phi = positive("phi", phi)
        self.mode = mode
        cfg = MODES[mode]
        solver = solver or cfg["solver"]
        if settings is None and mode in ("converged", "reference") and str(solver).upper() != "OSQP":
            settings = REFERENCE_SETTINGS.get(solver.upper())
        if settings is None and str(solver).upper() == "OSQP":
            settings = cfg.get("settings")
        direct = cfg["direct"] and str(solver).upper() == "OSQP" if direct is None else direct
        self.solver = QPSolver(solver, settings, direct=direct, codegen=cfg.get("codegen", False))
        self.max_iter = cfg["max_iter"] if sqp_iterations is None else int(sqp_iterations)
        self.tol = cfg["tol"] if sqp_tol is None else positive("sqp_tol", sqp_tol)
        self.max_backtracks = cfg["max_backtracks"]
        #: per-step time budget [s]: when it runs out the best feasible input so far is used
        self.deadline = None if deadline is None else positive("deadline", deadline)
        if self.max_iter < 1:
            raise SpecError("sqp_iterations", f"must be >= 1, got {sqp_iterations!r}")
        self.substeps = int(model_substeps)
        self.shift_warm_start = shift_warm_start
        self.nominal = MinNormLaw(system, hierarchy)
        self.u_min, self.u_max = system.input_bounds()
        self.tasks = hierarchy.tasks
        n_bar, self.limits = 0, None
        #: the law rolled out for the warm starts: kappa, through the safety filter with joint limits
        self.warm_law = self.nominal
        if self.barriers is not None:
            n_bar = self.barriers.count
            self.limits = self.barriers.state_rows(system.nx)
            self.warm_law = MinNormLaw(system, hierarchy, barriers=self.barriers)
            # level 1's warm-start input projected onto all its hard rows (barrier and CLF rows, U),
            # by the least-violation projection: a conflict is a result that still breaks a row
            self.first_filter = SafetyFilter(system.nu, n_bar + len(hard_tasks(hierarchy, 1)),
                                             self.u_min, self.u_max, slack_weight=LEAST_VIOLATION_WEIGHT)
            self.filter_solver = QPSolver("OSQP", direct=True)       # its own: the levels' counts stay theirs
        self.levels = []
        for p in range(1, n_levels_solved(hierarchy) + 1):
            cost_tasks = [t for lv in hierarchy.levels[:p + 1] for t in lv]        # I_p u J_p
            soft = soft_tasks(hierarchy, p)
            qp = LevelQP(system.nx, system.nu, self.N, sum(2 * t.dim for t in cost_tasks), len(self.tasks),
                         sum(2 * t.dim for t in self.tasks), n_bar + len(hard_tasks(hierarchy, p)), len(soft),
                         [t.nu for t in soft], self.phi * self.h, self.u_min, self.u_max,
                         limits=None if self.limits is None else self.limits[0])
            self.levels.append((p, cost_tasks, qp))
        self.reset()

    def reset(self):
        self._previous = {}      # level -> U of the last control step, for the shifted warm start
        self._mu = {}            # level -> terminal multipliers of the last control step
        self._t_previous = None

    def _shifted(self, p, x0, grid, refs):
        """(U, X): the previous step's U of level p shifted by one interval, the nominal input appended,
        and its rollout (when exactly one interval has passed since that step)."""
        U = self._previous.get(p)
        if U is None or not self.shift_warm_start or abs(grid.t[0] - self._t_previous - self.h) > 1e-9:
            return None
        X = rollout(self.system, x0, U[1:], self.h, self.substeps)          # x_0 .. x_{N-1}
        tail = self.warm_law(grid.t[-2], X[-1], refs.at(grid.t[-2]))
        x_N = rk4_zoh(self.system, X[-1], tail, self.h, self.substeps)
        return np.vstack([U[1:], tail[None, :]]), np.vstack([X, x_N[None, :]])

    def step(self, t, x, refs) -> StepResult:
        t_start = time.perf_counter()
        x = self.system.check_state(x)
        grid = Grid.build(t, self.h, self.N, refs, [tk.name for tk in self.tasks])
        refs_at = refs.at(t)
        ts = TaskSpace(self.system, self.hierarchy, t, x, refs_at)
        X_nom, U_nom = nominal_rollout(self.system, self.warm_law, x, grid, refs, self.substeps)
        U_best, X_best = U_nom, X_nom
        status, iterations, fallback, failures = [], [], None, 0
        info = {"levels": []}
        qp_time = 0.0
        until = None if self.deadline is None else t_start + self.deadline
        for p, cost_tasks, qp in self.levels:
            if until is not None and time.perf_counter() > until:
                # out of time: the previous level's input is feasible for everything above
                status += ["deadline"] * (len(self.levels) - p + 1)
                info["deadline_hit"] = True
                self._forget(p)
                break
            u_prev = U_best[0]
            rows = first_step_rows(ts, self.hierarchy, p, u_prev, self.barriers)
            if self.barriers is not None and p == 1:
                warm = self._barrier_warm_start(rows, U_best, X_best)
                if warm is None:
                    # no input meets the barrier rows, level 1's CLF rows and U: the limits win
                    failures += 1
                    status.append("barrier_conflict")
                    iterations.append(0)
                    fallback = "level 1 conflicts with the joint limits: nominal input filtered by the joint limits"
                    info["barrier_conflict"] = True
                    info["levels"].append({"p": 1, "status": "barrier_conflict", "iterations": 0})
                    self._forget(1)
                    break
                U_best, X_best = warm
            problem = LevelProblem(self.system, cost_tasks, self.tasks, grid, x, self.phi, self.substeps,
                                   V_bound=terminal_values(self.system, self.tasks, X_best[-1], grid),
                                   limits=self.limits)
            nu_w = np.array([tk.nu for tk in soft_tasks(self.hierarchy, p)])

            def slack_cost(u0, rows=rows, nu_w=nu_w):
                return float(np.sum(nu_w * np.maximum(rows.Gs @ u0 - rows.hs, 0.0) ** 2))

            U0, X0 = self._pick_warm_start(p, U_best, X_best, problem, rows, slack_cost, x, grid, refs)
            sol = solve_level(qp, self.solver, problem, rows, U0, slack_cost, self.max_iter, self.tol,
                              X0=X0, mu0=self._mu.get(p), max_backtracks=self.max_backtracks,
                              deadline=until)
            if sol.status == "deadline":
                info["deadline_hit"] = True
            qp_time += sol.qp_time
            level_info = {"p": p, "status": sol.status, "iterations": sol.iterations,
                          "step_norms": sol.step_norms, "merits": sol.merits}
            if sol.status not in SUCCESS:
                failures += 1
                status.append(sol.status)
                iterations.append(sol.iterations)
                fallback = (f"level {p} failed ({sol.status}): "
                            + ("nominal input" if p == 1 else f"level {p - 1} input kept"))
                if p == 1 and self.barriers is not None:
                    fallback += ", filtered by the joint limits"
                info["levels"].append(level_info)
                self._forget(p)
                break
            if not problem.acceptable(sol.X):
                # back along the segment to the feasible warm start until the terminal bounds hold
                sol.U, sol.X, alpha = restore_feasibility(problem, U0, sol.U, X0=X0)
                level_info["restored_alpha"] = alpha
                if alpha == 0.0:
                    sol.status = level_info["status"] = "warm_start"
            u0 = sol.U[0]
            level_info.update(u0=u0.tolist(), hard_residual=float(np.max(rows.Gh @ u0 - rows.hh, initial=-np.inf)),
                              soft_rows=(rows.Gs @ u0 - rows.hs).tolist(),
                              terminal_margin=(problem.V_bound - problem.terminal_values(sol.X)).tolist())
            info["levels"].append(level_info)
            status.append(sol.status)
            iterations.append(sol.iterations)
            U_best, X_best = sol.U, sol.X
            self._previous[p] = sol.U
            self._mu[p] = sol.mu
        info["qp_time"] = qp_time
        self._t_previous = t
        return StepResult(u=U_best[0].copy(), status=status, fallback=fallback, failures=failures,
                          solve_time=time.perf_counter() - t_start, iterations=iterations, info=info)

    def _barrier_warm_start(self, rows, U, X):
        """(U, X): the filtered nominal rollout ``U`` with u_0 moved to the nearest input meeting level
        1's hard rows (barrier and CLF rows) and U, or None when there is none (a conflict).

        The filter keeps the barrier rows at every step of the rollout, but the filtered u_0 may break
        the CLF rows of level 1; the SQP needs a warm start meeting all first-step rows (its iterates
        are convex combinations of points that meet them, so they hold at every iterate).
        """
        if BarrierFilter.meets(rows.Gh, rows.hh, U[0]):
            return U, X
        u0 = self.first_filter.project(rows.Gh, rows.hh, U[0], self.filter_solver)
        if u0 is None or not BarrierFilter.meets(rows.Gh, rows.hh, u0, 1e-7):
            return None
        U = np.vstack([u0[None, :], U[1:]])
        return U, rollout(self.system, X[0], U, self.h, self.substeps)

    def _forget(self, p: int) -> None:
        """Drop the shifted warm starts of levels p.. (not solved this step, so they would be stale)."""
        for q in range(p, len(self.levels) + 1):
            self._previous.pop(q, None)
            self._mu.pop(q, None)

    def _pick_warm_start(self, p, U_feasible, X_feasible, problem, rows, slack_cost, x, grid, refs):
        """(U, X): the feasible warm start, or the shifted previous solution if feasible and cheaper."""
        shifted = self._shifted(p, x, grid, refs)
        if shifted is None:
            return U_feasible, X_feasible
        U_shift, X_shift = shifted
        u0 = U_shift[0]
        if np.any(rows.Gh @ u0 > rows.hh) or np.any(u0 < self.u_min) or np.any(u0 > self.u_max):
            return U_feasible, X_feasible
        if np.max(problem.violation(X_shift), initial=0.0) > 0.0:
            return U_feasible, X_feasible
        if problem.limit_violation(X_shift) > problem.limit_violation(X_feasible) + 1e-12:
            return U_feasible, X_feasible
        cost_shift = problem.stage_cost(X_shift, U_shift) + slack_cost(u0)
        cost_feas = problem.stage_cost(X_feasible, U_feasible) + slack_cost(U_feasible[0])
        return (U_shift, X_shift) if cost_shift < cost_feas else (U_feasible, X_feasible)
