"""The prediction horizon: the grid t_k = t + k h (k = 0..N), rollouts, and the task quantities along it.

Everything except the rollout (sequential by nature) is vectorized over the stages:

    eta_i(x_k) = (h_i(q_k) - y_d(t_k),  J_i(q_k) dq_k - dy_d(t_k))
    E_i(x_k)   = d eta_i / d x = [[J_i, 0], [Jdot_i, J_i]]          (Jdot_i = d/dq (J_i dq))
    V_i(x_k)   = eta^T P_eps eta,   grad V_i = 2 E_i^T P_eps eta
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ...exceptions import SpecError
from ...model.discretization import rk4_zoh
from ...model.system import System
from ...tasks.references import References, Setpoint
from ...tasks.task import Task
from ..rates import StepRates

#: a law evaluated along a rollout: (t, x, setpoints at t) -> u
Law = Callable[[float, np.ndarray, dict[str, Setpoint]], np.ndarray]


@dataclass
class Grid:
    """Times and references of a horizon: ``yd[name]``, ``dyd[name]``, ``ddyd[name]`` have shape
    (N+1, m); ``setpoints[k]`` is {task: (y_d, dy_d, ddy_d)} at t_k (what the nominal law reads, made
    from those arrays when first asked for); ``cache`` holds what the compiled numerics stack from them
    once per horizon.
    """

    t: np.ndarray
    h: float
    yd: dict
    dyd: dict
    ddyd: dict = field(default_factory=dict)
    cache: dict = field(default_factory=dict)
    _setpoints: list | None = None

    @classmethod
    def build(cls, t0: float, h: float, N: int, refs: References, names: Iterable[str]) -> Grid:
        """The grid t_k = t0 + k h, k = 0..N, with the references of the tasks ``names``."""
        times = t0 + h * np.arange(N + 1)
        along = refs.along(times)
        yd = {n: along[n][0] for n in names}
        dyd = {n: along[n][1] for n in names}
        for n in refs.unchecked:            # the schedules that are not finite by construction
            if n in yd and not (np.all(np.isfinite(yd[n])) and np.all(np.isfinite(dyd[n]))):
                k = int(np.nonzero(~(np.isfinite(yd[n]).all(-1) & np.isfinite(dyd[n]).all(-1)))[0][0])
                raise SpecError(f"setpoints.{n}", f"is not finite at t = {times[k]:g} s (on the prediction horizon)")
        return cls(times, h, yd, dyd, {n: along[n][2] for n in names})

    def setpoint(self, k: int) -> dict[str, Setpoint]:
        """{task: (y_d, dy_d, ddy_d)} at t_k (k may count from the end)."""
        return {n: (self.yd[n][k], self.dyd[n][k], self.ddyd[n][k]) for n in self.yd}

    @property
    def setpoints(self) -> list[dict[str, Setpoint]]:
        """:meth:`setpoint` at each t_k."""
        if self._setpoints is None:
            self._setpoints = [self.setpoint(k) for k in range(len(self.t))]
        return self._setpoints

    @property
    def N(self) -> int:
        """The number of intervals."""
        return len(self.t) - 1

    def same_setpoints(self, other: Grid) -> bool:
        """Whether ``other`` has the same step and the same set-points, bit for bit, at every t_k (its
        times may differ by rounding): a linearization taken on one then holds on the other.
        """
        if other is self:
            return True
        if other.h != self.h or len(other.t) != len(self.t) or other.yd.keys() != self.yd.keys():
            return False
        return all(n in theirs and np.array_equal(mine[n], theirs[n]) for mine, theirs in
                   ((self.yd, other.yd), (self.dyd, other.dyd), (self.ddyd, other.ddyd)) for n in mine)


def rollout(system: System, x0: np.ndarray, U: np.ndarray, h: float, substeps: int) -> np.ndarray:
    """X (..., N+1, nx) of the model x_{k+1} = Phi(x_k, u_k) under input sequences U (..., N, nu).

    Several sequences (leading dimensions of U) are rolled out together, one batched step at a time,
    or one after the other with plain floats when the system offers that path (faster for a few).
    """
    if U.ndim == 3 and system.has_float_dynamics and U.shape[0] <= 16:
        return np.stack([rollout(system, x0, Uk, h, substeps) for Uk in U])
    N = U.shape[-2]
    X = np.empty(U.shape[:-2] + (N + 1, x0.size))
    X[..., 0, :] = x0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k in range(N):      # a trial step may blow the prediction up: its merit is then not finite
            X[..., k + 1, :] = rk4_zoh(system, X[..., k, :], U[..., k, :], h, substeps)
    return X


def nominal_rollout(system: System, law: Law, x0: np.ndarray, grid: Grid, refs: References,
                    substeps: int, rates: StepRates | None = None,
                    compiled: Any = None) -> tuple[np.ndarray, np.ndarray]:
    """(X, U) of the closed loop of the nominal law kappa over the horizon (Algorithm 1, first line).

    With rate bounds each u_k is clipped to them (from u_{k-1}, or the previous input for k = 0), so
    that the rollout is a feasible point of every level. ``compiled`` (a
    :class:`lexmpc.controllers.mpc.compiled_horizon.CompiledHorizon` with its nominal law; not with
    rate bounds) does the whole rollout in one compiled call; a compiled horizon with the law alone
    (joint limits, ``law`` filters) gives the intervals Phi.
    """
    N = grid.N
    bounded = rates is not None and rates.rates.has_bounds
    if compiled is not None and compiled.has_nominal and not bounded and compiled.N == N:
        with np.errstate(over="ignore", invalid="ignore"):
            return compiled.nominal(x0, grid.t, None, grid)
    X = np.empty((N + 1, x0.size))
    U = np.empty((N, system.nu))
    X[0] = x0
    step: Callable[[np.ndarray, np.ndarray], np.ndarray] = compiled.step if compiled is not None and \
        getattr(compiled, "has_step", False) else (lambda x, u: rk4_zoh(system, x, u, grid.h, substeps))
    # a plan that blows up ends in the MPC's numerical-failure fallback (gravity compensation, counted)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for k in range(N):
            U[k] = law(grid.t[k], X[k], refs.at(grid.t[k]))
            if bounded and rates is not None:
                U[: k + 1] = rates.limit(U[: k + 1], start=k)
            X[k + 1] = step(X[k], U[k])
    return X, U


def task_eta(system: System, task: Task, X: np.ndarray, yd: np.ndarray, dyd: np.ndarray) -> np.ndarray:
    """Eta of one task at every row of X, shape (K, 2m)."""
    n = system.n
    q, dq = X[..., :n], X[..., n:]
    J = task.output.jacobian(q)
    return np.concatenate([task.output.value(q) - yd, np.einsum("...ij,...j->...i", J, dq) - dyd], axis=-1)


def task_eta_jacobian(system: System, task: Task, X: np.ndarray, yd: np.ndarray,
                      dyd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eta, E) of one task at every row of X: shapes (K, 2m) and (K, 2m, nx)."""
    n = system.n
    q, dq = X[..., :n], X[..., n:]
    out = task.output
    J = out.jacobian(q)
    Jd = out.jdot(q, dq)
    eta = np.concatenate([out.value(q) - yd, np.einsum("...ij,...j->...i", J, dq) - dyd], axis=-1)
    Z = np.zeros_like(J)
    E = np.concatenate([np.concatenate([J, Z], axis=-1), np.concatenate([Jd, J], axis=-1)], axis=-2)
    return eta, E


def terminal_values(system: System, tasks: list[Task], x_N: np.ndarray, grid: Grid) -> np.ndarray:
    """V_l(x_N) at the end of the horizon (t + T) for every task l; x_N (..., nx) -> (..., n_tasks)."""
    return np.stack([t.clf.V(task_eta(system, t, x_N, grid.yd[t.name][-1], grid.dyd[t.name][-1]))
                     for t in tasks], axis=-1)
