"""The pointwise hierarchical CLF-QP (14)-(15) (Basso & Pettersen), one DPP problem per level.

    level 1:   min_u  u^T u + sum_j nu_j delta_j^2
               s.t.   L_f V_i + L_g V_i u + sigma_i <= 0          i in I_1
                      L_f V_j + L_g V_j u + sigma_j <= delta_j    j in J_1
                      u in U
    level p:   the CLF rows of I_1 replaced by the priority rows (16) for i in I_p, J_p = level p+1.

Each level's problem is built once with Parameters for its rows and solved again at every step.
Fallbacks (documented): a failed level p >= 2 keeps u*_{p-1}; a failed level 1 uses the nominal
law (clipped to U). Each is logged in the step's status and counted. With joint limits
(``barriers``, :class:`lexmpc.limits.JointLimits`) their rows come first at every level, above all
tasks; a level-1 failure (for example a task that pulls beyond a limit) then gives the nominal input
passed through the safety filter (:class:`lexmpc.limits.SafetyFilter`), the input nearest to it that
meets the barrier rows.
"""

from __future__ import annotations

import time

import cvxpy as cp
import numpy as np

from ..exceptions import SpecError, describe
from ..limits.joint_limits import JointLimits
from ..limits.safety_filter import FilterOutcome, SafetyFilter
from ..model.system import System
from ..qp import QPBackend, QPSolver, SolveOutcome, input_box
from ..qp.backend import failed
from ..tasks.binding import check_outputs_once
from ..tasks.hierarchy import Hierarchy
from ..tasks.references import References
from ..tasks.taskspace import TaskSpace
from .base import (
    Controller,
    Fallback,
    FallbackKind,
    LevelReport,
    Status,
    StepResult,
    check_binding,
    check_references,
    check_time,
    clip_to_bounds,
)
from .nominal import MinNormLaw
from .rows import FirstStepRows, first_step_rows


class PointwiseLevel:
    """The DPP problem of one level: variables u, delta; Parameters G_h, h_h, G_s, h_s.

    Args:
        nu: the number of inputs.
        n_hard: the number of hard rows.
        slack_weights: nu_j of the soft rows (one per soft row; none below the last level).
        u_min: lower input bounds.
        u_max: upper input bounds.
    """

    def __init__(self, nu: int, n_hard: int, slack_weights: np.ndarray, u_min: np.ndarray, u_max: np.ndarray):
        n_soft = len(slack_weights)
        self.u = cp.Variable(nu, name="u")
        self.Gh = cp.Parameter((n_hard, nu), name="Gh")
        self.hh = cp.Parameter(n_hard, name="hh")
        cost = cp.sum_squares(self.u)
        cons = [self.Gh @ self.u <= self.hh]
        self.delta = None
        if n_soft:
            self.delta = cp.Variable(n_soft, name="delta")
            self.Gs = cp.Parameter((n_soft, nu), name="Gs")
            self.hs = cp.Parameter(n_soft, name="hs")
            cons.append(self.Gs @ self.u - self.delta <= self.hs)
            cost = cost + cp.sum_squares(cp.multiply(np.sqrt(slack_weights), self.delta))
        cons += input_box(self.u, u_min, u_max).values()
        self.cvxpy_problem = cp.Problem(cp.Minimize(cost), cons)
        self._backends: dict[tuple, QPBackend] = {}    # one per solver (path, name, settings)

    def solve(self, rows: FirstStepRows, solver: QPSolver) -> tuple[SolveOutcome, np.ndarray | None]:
        """Solve with the rows of this step.

        Returns:
            ``(outcome, u)``; u is None when the solve failed.
        """
        values = [(self.Gh, rows.Gh), (self.hh, rows.hh)]
        if self.delta is not None:
            values += [(self.Gs, rows.Gs), (self.hs, rows.hs)]
        t0 = time.perf_counter()
        try:
            backend = self._backends.get(solver.key)
            if backend is None:
                for param, value in values:          # CVXPY compiles its map from valued Parameters
                    param.value = value
                backend = self._backends[solver.key] = solver.make_backend(self.cvxpy_problem, [self.u])
            for param, value in values:
                backend.set(param, value)
        except (KeyboardInterrupt, SystemExit):
            raise
        except Exception as exc:             # rows that cannot be set (not finite, say): a failed solve
            return failed("bad_data", t0, describe(exc)), None
        out = solver.solve(backend)
        if not out.ok:
            return out, None
        try:
            u = np.asarray(backend.value(self.u), dtype=float).copy()
        except Exception as exc:
            return failed("solver_error", t0, describe(exc)), None
        if u.shape != (self.u.size,) or not np.all(np.isfinite(u)):
            return failed("non_finite", t0, "the QP's solution is not finite"), None
        return out, u


class PointwiseCLFQP(Controller):
    """Hierarchical CLF-QP controller: levels 1..k-1 of (14)-(15), returns u*_{k-1}.

    Args:
        system: the model.
        hierarchy: the tasks and their priorities.
        solver: the QP solver by name.
        settings: its settings (default: :data:`lexmpc.qp.settings.DEFAULT_SETTINGS`).
        barriers: joint limits, hard rows above every task, or None.
    """

    name = "pointwise"

    def __init__(self, system: System, hierarchy: Hierarchy, solver: str = "OSQP", settings: dict | None = None,
                 barriers: JointLimits | None = None):
        check_binding(system, hierarchy, barriers)
        self.system, self.hierarchy = system, hierarchy
        #: joint limits as barrier rows above every task, or None
        self.barriers = barriers if barriers is not None and barriers.count else None
        n_bar = self.barriers.count if self.barriers is not None else 0
        self.solver = QPSolver(solver, settings)
        self.nominal = MinNormLaw(system, hierarchy)
        self.u_min, self.u_max = system.input_bounds()
        self.levels = [PointwiseLevel(system.nu, n_bar + len(hierarchy.hard_tasks(p)),
                                      np.array([t.slack_weight for t in hierarchy.soft_tasks(p)]),
                                      self.u_min, self.u_max)
                       for p in range(1, hierarchy.solved_levels + 1)]
        self.filter = SafetyFilter(system.nu, n_bar, self.u_min, self.u_max) if n_bar else None

    def step(self, t: float, x: np.ndarray, references: References) -> StepResult:
        """Levels 1..k-1 in order; a failed level falls back (module docstring)."""
        t0 = time.perf_counter()
        x = self.system.check_state(x)
        t = check_time(t)
        check_references(references)
        check_outputs_once(self.system, self.hierarchy, x)
        try:
            return self._step(t0, t, x, references)
        except SpecError:
            raise
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
            u, _ = clip_to_bounds(self.system.gravity(x[: self.system.n]), self.u_min, self.u_max)
            return StepResult(u=u, status=(Status.FAILED,), failures=1, solve_time=time.perf_counter() - t0,
                              fallback=Fallback(FallbackKind.GRAVITY, cause=f"the CLF-QP failed ({describe(exc)})"))

    def _step(self, t0: float, t: float, x: np.ndarray, references: References) -> StepResult:
        filter_failures = self.filter.failures if self.filter is not None else 0
        setpoints = references.at(t)
        ts = TaskSpace(self.system, self.hierarchy, t, x, setpoints)
        u_prev: np.ndarray | None = None
        fallback, reports = None, []
        for p, level in enumerate(self.levels, start=1):
            rows = first_step_rows(ts, self.hierarchy, p, u_prev, self.barriers)
            out, u = level.solve(rows, self.solver)
            if u is not None:
                u_prev = u
                reports.append(LevelReport(p, Status.OK, iterations=1, u0=u, hard_residual=rows.hard_residual(u),
                                           soft_residuals=rows.soft_residuals(u), qp_time=out.time))
                continue
            reports.append(LevelReport(p, Status.SOLVER_FAILED, solver_status=out.status, solver_reason=out.reason,
                                       qp_failures=1, qp_time=out.time))
            cause = f"failed ({out.status})"
            if u_prev is None:
                u_prev = self.nominal.evaluate(t, x, setpoints)[0]
                filtered = False
                if self.filter is not None and self.barriers is not None:
                    # the limits come first: a level-1 conflict with them (or any failure) gives the
                    # nominal input made safe, the input nearest to it that meets the barrier rows
                    u_prev, outcome = self.filter.apply(*self.barriers.rows(ts), u_prev)
                    filtered = outcome is not FilterOutcome.FAILED
                fallback = Fallback(FallbackKind.NOMINAL_INPUT, p, cause, filtered)
            else:
                fallback = Fallback(FallbackKind.PREVIOUS_LEVEL, p, cause)
            break
        if u_prev is None:         # no level at all, which a Hierarchy does not allow
            raise RuntimeError("PointwiseCLFQP.step: the hierarchy has no level")
        u, excess = clip_to_bounds(u_prev, self.u_min, self.u_max)
        filter_failures = (self.filter.failures if self.filter is not None else 0) - filter_failures
        return StepResult(u=u, status=tuple(r.status for r in reports), fallback=fallback,
                          failures=sum(not r.status.usable for r in reports), solve_time=time.perf_counter() - t0,
                          levels=tuple(reports), solver_failures=sum(r.qp_failures for r in reports) + filter_failures,
                          bound_excess=excess)
