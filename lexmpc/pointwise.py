"""The pointwise hierarchical CLF-QP (14)-(15) (Basso & Pettersen), one DPP problem per level.

    level 1:   min_u  u^T u + sum_j nu_j delta_j^2
               s.t.   L_f V_i + L_g V_i u + sigma_i <= 0          i in I_1
                      L_f V_j + L_g V_j u + sigma_j <= delta_j    j in J_1
                      u in U
    level p:   the CLF rows of I_1 replaced by the priority rows (16) for i in I_p, J_p = level p+1.

Each level's problem is built once with Parameters for its rows and solved again at every step.
Fallbacks (documented): a failed level p >= 2 keeps u*_{p-1}; a failed level 1 uses the nominal
law (clipped to U). Each is logged in the step's status and counted. With joint limits
(``barriers``, lexmpc/barriers.py) their rows come first at every level, above all tasks; a level-1
failure (for example a task that pulls beyond a limit) then gives the nominal input passed through a
safety filter, the input nearest to it that meets the barrier rows.
"""
from __future__ import annotations

import time

import cvxpy as cp
import numpy as np

from .barriers import SafetyFilter  # the safety filter lives with the rows it keeps
from .controller import Controller, StepResult
from .nominal import MinNormLaw
from .qp import QPSolver
from .rows import first_step_rows, hard_tasks, n_levels_solved, soft_tasks
from .taskspace import TaskSpace


class PointwiseLevel:
    """The DPP problem of one level: variables u, delta; Parameters G_h, h_h, G_s, h_s."""

    def __init__(self, nu: int, n_hard: int, n_soft: int, nu_weights: np.ndarray, u_min, u_max):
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
            cost = cost + cp.sum_squares(cp.multiply(np.sqrt(nu_weights), self.delta))
        lo, hi = np.isfinite(u_min), np.isfinite(u_max)
        if lo.any():
            cons.append(self.u[np.nonzero(lo)[0]] >= u_min[lo])
        if hi.any():
            cons.append(self.u[np.nonzero(hi)[0]] <= u_max[hi])
        self.problem = cp.Problem(cp.Minimize(cost), cons)

    def set_rows(self, rows) -> None:
        self.Gh.value, self.hh.value = rows.Gh, rows.hh
        if self.delta is not None:
            self.Gs.value, self.hs.value = rows.Gs, rows.hs


class PointwiseCLFQP(Controller):
    """Hierarchical CLF-QP controller: levels 1..k-1 of (14)-(15), returns u*_{k-1}."""

    name = "pointwise"

    def __init__(self, system, hierarchy, solver: str = "OSQP", settings: dict | None = None, barriers=None):
        self.system, self.hierarchy = system, hierarchy
        #: joint limits as barrier rows above every task (lexmpc/barriers.py), or None
        self.barriers = barriers
        n_bar = barriers.count if barriers is not None else 0
        self.solver = QPSolver(solver, settings)
        self.nominal = MinNormLaw(system, hierarchy)
        self.u_min, self.u_max = system.input_bounds()
        self.levels = []
        for p in range(1, n_levels_solved(hierarchy) + 1):
            soft = soft_tasks(hierarchy, p)
            self.levels.append(PointwiseLevel(system.nu, n_bar + len(hard_tasks(hierarchy, p)), len(soft),
                                              np.array([t.nu for t in soft]), self.u_min, self.u_max))
        self.filter = SafetyFilter(system.nu, n_bar, self.u_min, self.u_max) if n_bar else None

    def step(self, t, x, refs) -> StepResult:
        t0 = time.perf_counter()
        x = self.system.check_state(x)
        refs_at = refs.at(t)
        ts = TaskSpace(self.system, self.hierarchy, t, x, refs_at)
        u_prev, status, fallback, failures = None, [], None, 0
        residuals, slacks = [], []
        for p, level in enumerate(self.levels, start=1):
            rows = first_step_rows(ts, self.hierarchy, p, u_prev, self.barriers)
            level.set_rows(rows)
            out = self.solver.solve(level.problem, [level.u])
            if out.ok:
                u_prev = level.u.value.copy()
                status.append("ok")
                residuals.append(float(np.max(rows.Gh @ u_prev - rows.hh)))
                slacks.append(level.delta.value.tolist() if level.delta is not None else [])
                continue
            status.append(out.status)
            failures += 1
            if u_prev is None:
                u_prev = self.nominal.evaluate(t, x, refs_at)[0]
                fallback = f"level {p} failed ({out.status}): nominal law"
            else:
                fallback = f"level {p} failed ({out.status}): level {p - 1} input kept"
            if self.filter is not None and p == 1:
                # the limits come first: a level-1 conflict with them (or any failure) gives the
                # nominal input made safe, the input nearest to it that meets the barrier rows
                Gb, hb = self.barriers.rows(ts)
                self.filter.G.value, self.filter.h.value, self.filter.u_ref.value = Gb, hb, u_prev
                if self.solver.solve(self.filter.problem, [self.filter.u]).ok:
                    u_prev = self.filter.u.value.copy()
                    fallback += ", filtered by the joint limits"
            break
        info = {"hard_row_residual": residuals, "slacks": slacks}
        return StepResult(u=u_prev, status=status, fallback=fallback, failures=failures,
                          solve_time=time.perf_counter() - t0, info=info)
