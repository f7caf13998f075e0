"""Set-point schedules y_d(t) with their first and second time derivatives, and the references of a
hierarchy (one schedule per task).

Every schedule is called as ``schedule(t) -> (y_d, dy_d, ddy_d)``, each of shape (m,). Steps and
constants have zero derivatives; a :class:`Trajectory` supplies its own (used as feed-forward
ddy_d in (51) and in eta = (y - y_d, J dq - dy_d)).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..exceptions import SpecError
from ..validation import finite_vector, float_array, positive, whole_number
from .hierarchy import Hierarchy

#: (y_d, dy_d, ddy_d) at one instant
Setpoint = tuple[np.ndarray, np.ndarray, np.ndarray]


class Schedule:
    """Base class: a set-point of dimension ``dim`` as a function of time.

    A schedule is called as ``schedule(t)`` and gives ``(y_d, dy_d, ddy_d)``: h_{i,d} of the task
    error (21) and its first two time derivatives, each of shape (dim,).
    """

    dim: int
    #: its values are finite at every time by construction (checked when it was made)
    finite_by_construction: bool = False

    def __call__(self, t: float) -> Setpoint:
        """The set-point and its derivatives at time t.

        Args:
            t: the time [s].

        Returns:
            ``(y_d, dy_d, ddy_d)``, each of shape (dim,).
        """
        raise NotImplementedError

    def along(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(Y, DY, DDY)``, each (len(times), dim): the set-point and its derivatives at every time
        (a horizon's grid), the same numbers as calling the schedule at each.
        """
        at = [self(t) for t in times]
        y, dy, ddy = (np.array([np.ravel(a[i]) for a in at], dtype=float).reshape(len(at), self.dim)
                      for i in range(3))
        return y, dy, ddy

    def value(self, t: float) -> np.ndarray:
        """The set-point alone.

        Args:
            t: the time [s].

        Returns:
            y_d(t), shape (dim,).
        """
        return self(t)[0]

    @property
    def step_times(self) -> list[float]:
        """Times at which the set-point jumps (the metrics measure the time to halve each step)."""
        return []


class Constant(Schedule):
    """y_d(t) = value.

    Args:
        value: the set-point, a vector.
        field: its name in error messages.
    """

    finite_by_construction = True

    def __init__(self, value: Any, field: str = "setpoint"):
        self._value = finite_vector(field, value, min_size=1)
        self.dim = self._value.size
        self._zero = np.zeros(self.dim)

    def __call__(self, t: float) -> Setpoint:
        """The constant set-point, with zero derivatives.

        Args:
            t: the time [s].

        Returns:
            ``(value, 0, 0)``.
        """
        return self._value, self._zero, self._zero

    def along(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The constant at every time, with zero derivatives (one array each)."""
        zero = np.zeros((len(times), self.dim))
        return np.tile(self._value, (len(times), 1)), zero, zero.copy()

    @property
    def step_times(self) -> list[float]:
        """[0]: the set-point is a step at t = 0."""
        return [0.0]


class Steps(Schedule):
    """Piecewise-constant set-points: ``values[k]`` holds from ``times[k]`` until ``times[k+1]``.

    Args:
        times: increasing times starting at 0.
        values: one row of set-points per time, shape (len(times), m).
        field: the name in error messages.
    """

    finite_by_construction = True

    def __init__(self, times: Any, values: Any, field: str = "setpoint"):
        self.times = finite_vector(f"{field}.times", times)
        if self.times.size == 0 or self.times[0] != 0.0 or np.any(np.diff(self.times) <= 0):
            raise SpecError(f"{field}.times", "must start at 0 and increase strictly")
        vals = np.atleast_2d(float_array(f"{field}.values", values, "rows of numbers"))
        if vals.ndim != 2 or vals.shape[1] < 1:
            raise SpecError(f"{field}.values", f"expected one row of set-points per time, got shape {vals.shape}")
        if vals.shape[0] != self.times.size:
            raise SpecError(f"{field}.values", f"expected {self.times.size} rows (one per time), got {vals.shape[0]}")
        if not np.all(np.isfinite(vals)):
            raise SpecError(f"{field}.values", "entries must be finite")
        self.values = vals
        self.dim = vals.shape[1]
        self._zero = np.zeros(self.dim)

    def __call__(self, t: float) -> Setpoint:
        """The row in force at t, with zero derivatives (the step itself has none).

        Args:
            t: the time [s].

        Returns:
            ``(values[k], 0, 0)`` with times[k] <= t < times[k+1].
        """
        k = int(np.searchsorted(self.times, t, side="right")) - 1
        return self.values[max(k, 0)], self._zero, self._zero

    def along(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows in force at every time (one search for all), with zero derivatives."""
        k = np.maximum(np.searchsorted(self.times, times, side="right") - 1, 0)
        zero = np.zeros((len(times), self.dim))
        return self.values[k], zero, zero.copy()

    @property
    def step_times(self) -> list[float]:
        """The times of the rows."""
        return self.times.tolist()


class Trajectory(Schedule):
    """A smooth reference y_d(t) = fn(t); derivatives from ``dfn``, ``ddfn`` or central differences.

    Args:
        fn: y_d(t), returning ``dim`` numbers.
        dim: the dimension m.
        dfn: dy_d(t) (default: a central difference of fn).
        ddfn: ddy_d(t) (default: a second difference of fn).
        h: the step of the differences [s].
    """

    def __init__(self, fn: Callable, dim: int, dfn: Callable | None = None, ddfn: Callable | None = None,
                 h: float = 1e-4):
        for key, f in (("fn", fn), ("dfn", dfn), ("ddfn", ddfn)):
            if f is not None and not callable(f):
                raise SpecError(f"trajectory.{key}", f"must be a callable of t, got {f!r}")
        if fn is None:
            raise SpecError("trajectory.fn", "must be a callable of t")
        self.fn, self.dfn, self.ddfn = fn, dfn, ddfn
        self.dim, self.h = whole_number("trajectory.dim", dim), positive("trajectory.h", h)

    def __call__(self, t: float) -> Setpoint:
        """The reference and its derivatives at t.

        Args:
            t: the time [s].

        Returns:
            ``(y_d, dy_d, ddy_d)``, each of shape (dim,).

        Raises:
            SpecError: the functions fail or give the wrong size.
        """
        try:
            return self._evaluate(t)
        except SpecError:
            raise
        except Exception as exc:
            raise SpecError("trajectory", f"at t = {t:g} s the reference failed or has the wrong size "
                            f"({type(exc).__name__}: {exc}); it must give {self.dim} numbers") from None

    def _evaluate(self, t: float) -> Setpoint:
        h = self.h
        y = np.asarray(self.fn(t), dtype=float).reshape(self.dim)
        dy = (np.asarray(self.dfn(t), float) if self.dfn else (np.asarray(self.fn(t + h)) - self.fn(t - h)) / (2 * h))
        if self.ddfn:
            ddy = np.asarray(self.ddfn(t), float)
        else:
            ddy = (np.asarray(self.fn(t + h)) - 2 * y + self.fn(t - h)) / h**2
        return y, np.reshape(dy, self.dim), np.reshape(ddy, self.dim)


def as_schedule(value: Any, field: str) -> Schedule:
    """Accept a Schedule, or a constant vector."""
    if isinstance(value, Schedule):
        return value
    return Constant(value, field=field)


class References:
    """Set-point schedules keyed by task name, checked against a hierarchy (names and dimensions).

    Args:
        hierarchy: the tasks the references are for.
        schedules: {task name: :class:`Schedule` or a constant vector}, one per task.
    """

    def __init__(self, hierarchy: Hierarchy, schedules: dict):
        if not isinstance(hierarchy, Hierarchy):
            raise SpecError("hierarchy", f"expected a lexmpc.Hierarchy, got {type(hierarchy).__name__}")
        if not isinstance(schedules, dict):
            raise SpecError("setpoints", "expected a dict {task name: schedule}")
        hierarchy.check_names(schedules, "setpoints")
        self.hierarchy = hierarchy
        self.schedules: dict[str, Schedule] = {}
        for task in hierarchy.tasks:
            if task.name not in schedules:
                raise SpecError(f"setpoints.{task.name}", "missing: every task needs a set-point")
            s = as_schedule(schedules[task.name], f"setpoints.{task.name}")
            if s.dim != task.dim:
                raise SpecError(f"setpoints.{task.name}", f"has dimension {s.dim}, task has dimension {task.dim}")
            self.schedules[task.name] = s
        #: the tasks whose schedules may give values that are not finite (user functions of time)
        self.unchecked = tuple(n for n, s in self.schedules.items() if not s.finite_by_construction)

    def at(self, t: float) -> dict[str, Setpoint]:
        """Every task's set-point and its derivatives at time t.

        Args:
            t: the time [s].

        Returns:
            {task name: (y_d, dy_d, ddy_d)}.

        Raises:
            SpecError: a schedule fails at t (the error names its task).
        """
        try:
            return {name: s(t) for name, s in self.schedules.items()}
        except SpecError as exc:
            raise SpecError(f"setpoints.{self._failing(t)}", str(exc).split(": ", 1)[-1]) from None

    def along(self, times: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Every task's ``(Y, DY, DDY)`` at every time, each (len(times), dim): :meth:`at` over a grid.

        Raises:
            SpecError: a schedule fails at one of the times (the error names its task).
        """
        try:
            return {name: s.along(times) for name, s in self.schedules.items()}
        except SpecError:
            for t in times:
                self.at(t)             # the first failing time, with its task's name
            raise

    def _failing(self, t: float) -> str:
        for name, s in self.schedules.items():
            try:
                s(t)
            except SpecError:
                return name
        return "?"

    @property
    def step_times(self) -> dict[str, list[float]]:
        """{task name: the times its set-point jumps}."""
        return {name: s.step_times for name, s in self.schedules.items()}
