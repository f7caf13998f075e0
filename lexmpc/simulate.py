"""Closed-loop simulation: zero-order hold at the control period, a finer RK4 plant, one Log per run.

At t_k = k dt the controller sees x(t_k) and returns u_k, held over [t_k, t_k + dt); the plant is
integrated by ``substeps`` RK4 steps per period (10 by default), more finely than the MPC's model.
A run never dies on NaN: a non-finite input is replaced by gravity compensation (counted as the
fallback ``"simulator-guard"``); a non-finite plant state ends the run early with ``diverged=True``.
"""
from __future__ import annotations

import logging
import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from .controller import Controller, StepResult
from .discretize import rk4_zoh
from .errors import LexMPCError
from .problem import Problem
from .progress import Progress

log = logging.getLogger("lexmpc")


@dataclass
class Log:
    """Everything recorded at the control instants t_k of one run (arrays indexed by k)."""

    problem: str
    controller: str
    dt: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    y: dict
    yd: dict
    eta: dict
    V: dict
    step_time: np.ndarray
    status: list
    fallback: list
    failures: int
    diverged: bool = False
    info: list = field(default_factory=list)
    iterations: list = field(default_factory=list)
    nq: int = 0

    @property
    def fallbacks(self) -> int:
        return sum(f is not None for f in self.fallback)

    @property
    def deadline_hits(self) -> int:
        """Steps whose time budget ran out (the MPC's ``deadline``): the best feasible input was used."""
        return sum(bool(i.get("deadline_hit")) for i in self.info)

    def metrics(self, phi: float, weights: dict, step_times: dict | None = None) -> dict:
        from .metrics import compute_metrics
        return compute_metrics(self, phi, weights, step_times or {})


def simulate(problem: Problem, controller: Controller, duration: float | None = None,
             progress: bool | None = None) -> Log:
    """Run ``controller`` on ``problem`` for ``duration`` seconds (default: the scenario's)."""
    system, hierarchy, sc = problem.system, problem.hierarchy, problem.scenario
    x, refs = sc.validated(system, hierarchy)
    duration = sc.duration if duration is None else duration
    steps = int(round(duration / sc.dt))
    n, tasks = system.n, hierarchy.tasks
    T = np.arange(steps) * sc.dt
    X = np.full((steps, system.nx), np.nan)
    U = np.full((steps, system.nu), np.nan)
    Y = {t.name: np.full((steps, t.dim), np.nan) for t in tasks}
    YD = {t.name: np.full((steps, t.dim), np.nan) for t in tasks}
    ETA = {t.name: np.full((steps, 2 * t.dim), np.nan) for t in tasks}
    V = {t.name: np.full(steps, np.nan) for t in tasks}
    wall = np.zeros(steps)
    status, fallback, info, iterations = [], [], [], []
    failures, diverged = 0, False
    controller.reset()
    bar = Progress(steps, f"{problem.name} / {controller.name}", enabled=progress)
    for k in range(steps):
        t = T[k]
        X[k] = x
        t0 = time.perf_counter()
        try:
            res = controller.step(t, x, refs)
        except LexMPCError as exc:       # a controller bug or failure must not kill the run
            log.warning("t=%.2f: %s raised %s; gravity compensation used", t, controller.name, exc)
            res = StepResult(u=np.full(system.nu, np.nan), status=["error"], failures=1)
        wall[k] = time.perf_counter() - t0
        u = np.asarray(res.u, dtype=float)
        if not np.all(np.isfinite(u)):
            lo, hi = system.input_bounds()
            u = np.clip(system.gravity(x[:n]), lo, hi)
            res.fallback, res.failures = "simulator-guard", max(res.failures, 1)
            log.warning("t=%.2f: non-finite input from %s; gravity compensation used", t, controller.name)
        U[k] = u
        status.append(res.status)
        fallback.append(res.fallback)
        info.append(res.info)
        iterations.append(res.iterations)
        failures += res.failures
        refs_at = refs.at(t)
        for task in tasks:
            q, dq = x[:n], x[n:]
            yd, dyd, _ = refs_at[task.name]
            y = task.output.value(q)
            eta = np.concatenate([y - yd, task.output.jacobian(q) @ dq - dyd])
            Y[task.name][k], YD[task.name][k], ETA[task.name][k] = y, yd, eta
            V[task.name][k] = task.clf.V(eta)
        x = rk4_zoh(system, x, u, sc.dt, sc.substeps)
        if not np.all(np.isfinite(x)):
            log.error("t=%.2f: the plant state became non-finite; run stopped", t + sc.dt)
            diverged = True
            steps = k + 1
            break
        bar.update(k + 1)
    bar.close()
    cut = slice(0, steps)
    return Log(problem=problem.name, controller=controller.name, dt=sc.dt, t=T[cut], x=X[cut], u=U[cut],
               y={k: v[cut] for k, v in Y.items()}, yd={k: v[cut] for k, v in YD.items()},
               eta={k: v[cut] for k, v in ETA.items()}, V={k: v[cut] for k, v in V.items()},
               step_time=wall[cut], status=status, fallback=fallback, failures=failures,
               diverged=diverged, info=info, iterations=iterations, nq=n)
