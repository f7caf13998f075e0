"""Nominal task-priority laws: feedback linearization (39) over the null-space stack, with PD (65)
or min-norm RES-CLF commands (47)-(51).

    u = T(q) A^-1 (a - b),   a_i = mu_i + ddy_d,i                       (39), (51)
    PD:        mu_i = -Kp y~_i - Kd dy~_i                               (65)
    min-norm:  mu_i = kappa_i(x) = -psi0 psi1 / |psi1|^2 if psi0 > 0, else 0    (47)-(50)

A^-1 is applied level by level (see :mod:`lexmpc.stack`).

With joint limits (``barriers``, a :class:`lexmpc.barriers.JointLimits`) the law's input goes through
the safety filter :class:`lexmpc.barriers.BarrierFilter`, the input nearest to it that meets the
barrier rows G u <= h and the input bounds:

    u_f = argmin |u - kappa(x)|^2 + w 1^T s   s.t.   G u <= h + s,  s >= 0,  u in U

Reported in the StepResult: status ``["filtered"]`` when the filter changed the input; when no input
of U meets the rows, the least-violation input (status ``["barrier_infeasible"]``, a counted
fallback); when the filter's solve fails, the documented fallback of the law, gravity compensation.
"""
from __future__ import annotations

import time

import numpy as np

from .barriers import BarrierFilter
from .clf import min_norm
from .controller import Controller, StepResult
from .stack import DAMPING_THRESHOLD, NullSpaceStack
from .system import System
from .taskspace import TaskSpace
from .tasks import Hierarchy
from .validate import positive


class TaskPriorityLaw(Controller):
    """Feedback-linearizing task-priority law; subclasses choose the task commands mu_i."""

    def __init__(self, system: System, hierarchy: Hierarchy, damping_threshold: float = DAMPING_THRESHOLD,
                 barriers=None):
        self.system, self.hierarchy = system, hierarchy
        self.damping_threshold = positive("damping_threshold", damping_threshold)
        self.u_min, self.u_max = system.input_bounds()
        #: joint limits kept by the safety filter (lexmpc/barriers.py), or None
        self.barriers = barriers if barriers is not None and barriers.count else None
        self.filter = (BarrierFilter(self.barriers, system.nu, self.u_min, self.u_max)
                       if self.barriers is not None else None)

    def mu(self, task, rows) -> np.ndarray:
        raise NotImplementedError

    def evaluate(self, t: float, x: np.ndarray, refs_at: dict, clf_rows: bool = True):
        """u = kappa(x) at one state with references ``refs_at`` (a dict task -> (yd, dyd, ddyd)).

        Returns ``(u, taskspace, stack)``; u is clipped to the input bounds if the system has any.
        ``clf_rows=False`` leaves V, L_f V, L_g V out of the task space (the law does not need them).
        """
        ts = TaskSpace(self.system, self.hierarchy, t, x, refs_at, clf_rows=clf_rows)
        Js, accel, bs = [], [], []
        for level in self.hierarchy.levels:
            rows = [ts.rows[task.name] for task in level]
            Js.append(np.vstack([r.J for r in rows]))
            accel.append(np.concatenate([self.mu(task, r) + r.ddyd for task, r in zip(level, rows)]))
            bs.append(np.concatenate([r.b for r in rows]))                                  # (37)
        stack = NullSpaceStack(ts.Minv, Js, self.damping_threshold)
        u, _ = stack.solve(accel, bs)
        return np.clip(u, self.u_min, self.u_max), ts, stack

    def __call__(self, t: float, x: np.ndarray, refs_at: dict) -> np.ndarray:
        """kappa(x): the input alone (used by the MPC's nominal rollout), filtered with barriers."""
        u, ts, _ = self.evaluate(t, x, refs_at, clf_rows=False)
        return u if self.filter is None else self.filter(ts, u)[0]

    def step(self, t, x, refs) -> StepResult:
        t0 = time.perf_counter()
        x = self.system.check_state(x)
        try:
            u, ts, stack = self.evaluate(t, x, refs.at(t), clf_rows=False)
            ok = bool(np.all(np.isfinite(u)))
        except np.linalg.LinAlgError:
            ok, stack = False, None
        note = None
        if ok and self.filter is not None:
            u, note = self.filter(ts, u)
            ok = note != "failed"
        if ok:
            info = {"conditioning": stack.conditioning}
            if note is None:
                return StepResult(u=u, solve_time=time.perf_counter() - t0, info=info)
            info["barrier_filter"] = note
            if note == "filtered":
                return StepResult(u=u, status=["filtered"], solve_time=time.perf_counter() - t0, info=info)
            # no input of U keeps the limits: the one that violates the barrier rows least
            return StepResult(u=u, status=["barrier_infeasible"], fallback="joint limits: least violation",
                              failures=1, solve_time=time.perf_counter() - t0, info=info)
        # documented fallback: gravity compensation holds the robot where it is
        u = np.clip(self.system.gravity(x[: self.system.n]), self.u_min, self.u_max)
        return StepResult(u=u, status=["failed"], fallback="gravity", failures=1,
                          solve_time=time.perf_counter() - t0)


class PDLaw(TaskPriorityLaw):
    """Feedback linearization with PD task commands (65); Kp = 1, Kd = 5 in the paper."""

    name = "pd"

    def __init__(self, system, hierarchy, kp: float = 1.0, kd: float = 5.0, **kw):
        super().__init__(system, hierarchy, **kw)
        self.kp, self.kd = positive("kp", kp), positive("kd", kd)

    def mu(self, task, rows):
        m = task.dim
        return -self.kp * rows.eta[:m] - self.kd * rows.eta[m:]


class MinNormLaw(TaskPriorityLaw):
    """The nominal law (51): feedback linearization with min-norm RES-CLF commands (47)."""

    name = "nominal"

    def mu(self, task, rows):
        psi0, psi1 = task.clf.psi(rows.eta)
        return min_norm(psi0, psi1)
