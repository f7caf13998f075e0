"""The declarative spec: task outputs y = h(q) (20), tasks with their RES-CLFs, and the priority hierarchy.

    y_i = h_i(q),   J_i = dh_i/dq (23),   ddy_i = J_i ddq + Jdot_i dq (24)

An :class:`Output` is batched over leading dimensions like the system functions.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .clf import ResClf
from .derivatives import directional, jacobian
from .errors import SpecError, UnknownNameError
from .validate import positive

JDOT_STEP = 1e-5
JDOT_FD_STEP = 1e-3


class Output:
    """A task output y = h(q) of dimension ``dim`` with J(q) and Jdot(q, dq) dq.

    Give ``jacobian``, ``jdot_dq`` (and the matrix ``jdot``) when known in closed form; otherwise J comes from complex-step
    differentiation of ``h`` and Jdot dq = d^2/ds^2 h(q + s dq) from a central difference of exact
    complex-step directional derivatives (relative error about 1e-10). Set ``complex_step=False``
    for an ``h`` that cannot take complex input (central differences are then used throughout).
    """

    def __init__(self, h: Callable, dim: int, jacobian: Callable | None = None,
                 jdot_dq: Callable | None = None, complex_step: bool = True, name: str = "output",
                 jdot: Callable | None = None):
        if not callable(h):
            raise SpecError(f"{name}.h", "must be a callable h(q) -> y")
        self.h, self.dim, self.name = h, int(dim), name
        if self.dim < 1:
            raise SpecError(f"{name}.dim", f"must be >= 1, got {dim}")
        self._jac, self._jdot, self.complex_step = jacobian, jdot_dq, complex_step
        self._jdot_matrix = jdot

    def value(self, q) -> np.ndarray:
        return self.h(q)

    def jacobian(self, q) -> np.ndarray:
        """J(q), shape (..., dim, n)."""
        if self._jac is not None:
            return self._jac(q)
        return jacobian(self.h, q, self.complex_step)

    def jdot(self, q, dq) -> np.ndarray:
        """The matrix Jdot(q, dq) = sum_k dJ/dq_k dq_k = d/dq (J(q) dq), shape (..., dim, n).

        Given in closed form (``jdot``), else complex step on J when J is given in closed form (and
        complex-safe), else central differences.
        """
        if self._jdot_matrix is not None:
            return self._jdot_matrix(q, dq)
        exact = self.complex_step and self._jac is not None
        return directional(self.jacobian, q, dq, exact)

    def jdot_dq(self, q, dq) -> np.ndarray:
        """Jdot(q, dq) dq = d^2/ds^2 h(q + s dq) at s = 0, shape (..., dim)."""
        if self._jdot is not None:
            return self._jdot(q, dq)
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        size = max(1.0, float(np.max(np.abs(dq))))
        if self.complex_step:
            # central difference of exact complex-step first derivatives (error ~1e-10 relative)
            s = JDOT_STEP / size
            d_plus = directional(self.h, q + s * dq, dq, True)
            d_minus = directional(self.h, q - s * dq, dq, True)
            return (d_plus - d_minus) / (2.0 * s)
        # plain second difference of h (error ~1e-7 relative)
        s = JDOT_FD_STEP / size
        return (np.asarray(self.h(q + s * dq)) - 2.0 * np.asarray(self.h(q)) + self.h(q - s * dq)) / s**2


@dataclass
class Task:
    """One task: an output, its RES-CLF rate ``eps`` (43)-(46), CLF weight ``Q`` (45), cost weight
    ``weight`` (lambda_i of (62)) and slack weight ``nu`` (nu_j of (14)-(18), soft priority within a level).
    """

    name: str
    output: Output
    eps: float = 4.0
    Q: np.ndarray | None = None
    weight: float = 50.0
    nu: float = 1e3
    clf: ResClf = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name or any(c in self.name for c in " ,.="):
            raise SpecError("task.name", f"must be a non-empty string without spaces, commas, dots or '=', got {self.name!r}")
        if not isinstance(self.output, Output):
            raise SpecError(f"{self.name}.output", "must be an lexmpc.Output")
        self.weight = positive(f"{self.name}.weight", self.weight)
        self.nu = positive(f"{self.name}.nu", self.nu)
        self.clf = ResClf(self.output.dim, self.eps, self.Q, field=self.name)
        self.eps = self.clf.eps

    @property
    def dim(self) -> int:
        return self.output.dim


class Hierarchy:
    """Ordered priority levels, level 1 (highest) first; each level holds one or more tasks."""

    def __init__(self, levels: Sequence[Sequence[Task]]):
        levels = [list(level) for level in levels] if levels is not None else []
        if not levels:
            raise SpecError("hierarchy.levels", "needs at least one level")
        seen = set()
        for p, level in enumerate(levels, start=1):
            if not level:
                raise SpecError(f"hierarchy.levels[{p}]", "is empty; every level needs at least one task")
            for task in level:
                if not isinstance(task, Task):
                    raise SpecError(f"hierarchy.levels[{p}]", f"expected Task objects, got {type(task).__name__}")
                if task.name in seen:
                    raise SpecError(f"hierarchy.levels[{p}]", f"task name {task.name!r} is used twice")
                seen.add(task.name)
        self.levels: list[list[Task]] = levels
        self.tasks: list[Task] = [t for level in levels for t in level]
        self._by_name = {t.name: t for t in self.tasks}
        self.level_of = {t.name: p for p, level in enumerate(levels) for t in level}

    def __len__(self):
        return len(self.levels)

    def __getitem__(self, name: str) -> Task:
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownNameError("task", name, self._by_name) from None

    @property
    def names(self) -> list[str]:
        return [t.name for t in self.tasks]

    def check_names(self, names, field: str) -> None:
        for name in names:
            if name not in self._by_name:
                raise UnknownNameError(field, name, self._by_name)
