"""Set-point schedules y_d(t) with their first and second time derivatives.

Every schedule is called as ``schedule(t) -> (y_d, dy_d, ddy_d)``, each of shape (m,). Steps and
constants have zero derivatives; a :class:`Trajectory` supplies its own (used as feed-forward).
"""
from __future__ import annotations

import numpy as np

from .errors import SpecError
from .validate import finite_vector


class Schedule:
    """Base class: a set-point of dimension ``dim`` as a function of time."""

    dim: int

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def value(self, t: float) -> np.ndarray:
        return self(t)[0]

    @property
    def step_times(self) -> list[float]:
        """Times at which the set-point jumps (the metrics measure the time to halve each step)."""
        return []


class Constant(Schedule):
    """y_d(t) = value."""

    def __init__(self, value, field: str = "setpoint"):
        self._value = finite_vector(field, value)
        self.dim = self._value.size
        self._zero = np.zeros(self.dim)

    def __call__(self, t):
        return self._value, self._zero, self._zero

    @property
    def step_times(self):
        return [0.0]


class Steps(Schedule):
    """Piecewise-constant set-points: ``values[k]`` holds from ``times[k]`` until ``times[k+1]``."""

    def __init__(self, times, values, field: str = "setpoint"):
        self.times = finite_vector(f"{field}.times", times)
        if self.times.size == 0 or self.times[0] != 0.0 or np.any(np.diff(self.times) <= 0):
            raise SpecError(f"{field}.times", "must start at 0 and increase strictly")
        vals = np.atleast_2d(np.asarray(values, dtype=float))
        if vals.shape[0] != self.times.size:
            raise SpecError(f"{field}.values", f"expected {self.times.size} rows (one per time), got {vals.shape[0]}")
        if not np.all(np.isfinite(vals)):
            raise SpecError(f"{field}.values", "entries must be finite")
        self.values = vals
        self.dim = vals.shape[1]
        self._zero = np.zeros(self.dim)

    def __call__(self, t):
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.values[max(k, 0)], self._zero, self._zero

    @property
    def step_times(self):
        return self.times.tolist()


class Trajectory(Schedule):
    """A smooth reference y_d(t) = fn(t); derivatives from ``dfn``, ``ddfn`` or central differences."""

    def __init__(self, fn, dim: int, dfn=None, ddfn=None, h: float = 1e-4):
        self.fn, self.dfn, self.ddfn, self.dim, self.h = fn, dfn, ddfn, int(dim), h

    def __call__(self, t):
        h = self.h
        y = np.asarray(self.fn(t), dtype=float).reshape(self.dim)
        dy = (np.asarray(self.dfn(t), float) if self.dfn else (np.asarray(self.fn(t + h)) - self.fn(t - h)) / (2 * h))
        if self.ddfn:
            ddy = np.asarray(self.ddfn(t), float)
        else:
            ddy = (np.asarray(self.fn(t + h)) - 2 * y + self.fn(t - h)) / h**2
        return y, np.reshape(dy, self.dim), np.reshape(ddy, self.dim)


def as_schedule(value, field: str) -> Schedule:
    """Accept a Schedule, or a constant vector."""
    if isinstance(value, Schedule):
        return value
    return Constant(value, field=field)
