"""A hierarchy's outputs checked against the system they are used with, before a run.

At a state x = (q, dq) (the run's initial state, and two states near it) every task output must

* take a batch: h(q) for q of shape (k, n) returns (k, m), with m its declared ``dim``;
* give finite values, J (m, n) and Jdot dq (m,);
* have a Jacobian that agrees with central finite differences of h, and a Jdot dq that agrees with
  the second difference of h along dq.

The check runs once per (system, hierarchy) pair: when a controller takes its first step, or when
``simulate`` starts, whichever comes first (:func:`check_outputs_once`).

The Jacobian check is what catches an ``h`` that complex-step differentiation cannot handle (``abs``,
``np.linalg.norm``, ``min``/``max``, comparisons): complex step then gives a Jacobian of zeros and the
task would be ignored by every controller, silently. The error says what to do instead.
"""

from __future__ import annotations

import weakref

import numpy as np

from ..exceptions import SpecError
from ..model.system import System
from .hierarchy import Hierarchy
from .task import Task

#: relative step of the central differences of h
FD_STEP = 1e-6
#: relative step of the second difference of h along dq
FD2_STEP = 1e-4
#: allowed difference, relative to 1 + the largest entry (finite differences are good to ~1e-8 here)
J_TOL = 1e-5
JDQ_TOL = 1e-3


def _states(q: np.ndarray, dq: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The state and two deterministic nearby ones (so that no special point hides a mismatch)."""
    n = q.size
    wiggle = 0.05 * np.sin(1.0 + 2.3 * np.arange(n))
    spin = 0.3 * np.cos(0.7 + 1.7 * np.arange(n))
    return [(q, dq), (q + wiggle, dq + spin), (q - 0.5 * wiggle, dq - 0.8 * spin + 0.1)]


def check_output(system: System, task: Task, q: np.ndarray, dq: np.ndarray) -> None:
    """Check one task's output at (q, dq); a SpecError names the task and says what is wrong.

    Args:
        system: the system the output is used with.
        task: the task.
        q: coordinates, (n,).
        dq: velocities, (n,).
    """
    out, n, m = task.output, system.n, task.dim
    field = f"{task.name}.output"
    try:
        with np.errstate(all="ignore"):
            y = np.asarray(out.value(q), dtype=float)
            batch = np.asarray(out.value(np.stack([q, q])), dtype=float)
            J = np.asarray(out.jacobian(q), dtype=float)
            jdq = np.asarray(out.jdot_dq(q, dq), dtype=float)
    except SpecError:
        raise
    except Exception as exc:
        raise SpecError(field, f"evaluating the output at q = {np.round(q, 4).tolist()} failed "
                        f"({type(exc).__name__}: {exc})") from None
    if y.shape != (m,):
        raise SpecError(field, f"h(q) has shape {y.shape}, but the output declares dim = {m} (expected ({m},))")
    if batch.shape != (2, m):
        raise SpecError(field, f"h must be batched: for q of shape (2, {n}) it returned shape {batch.shape}, "
                        f"not (2, {m}); write h with q[..., k] and stack along the last axis")
    if J.shape != (m, n):
        raise SpecError(field, f"the Jacobian has shape {J.shape}, expected ({m}, {n})")
    if jdq.shape != (m,):
        raise SpecError(field, f"Jdot dq has shape {jdq.shape}, expected ({m},)")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(J)) and np.all(np.isfinite(jdq))):
        raise SpecError(field, f"h, J or Jdot dq is not finite at q = {np.round(q, 4).tolist()}")
    steps = FD_STEP * np.maximum(1.0, np.abs(q))
    J_fd = np.column_stack([(np.asarray(out.value(q + h * e), float) - np.asarray(out.value(q - h * e), float))
                            / (2 * h) for h, e in zip(steps, np.eye(n))])
    err = float(np.max(np.abs(J - J_fd)))
    if err > J_TOL * (1.0 + float(np.max(np.abs(J_fd)))):
        zero = not np.any(J)
        raise SpecError(field, f"its Jacobian {'is zero but ' if zero else ''}disagrees with finite differences of h "
                        f"at q = {np.round(q, 4).tolist()} (largest difference {err:.3g}). h is probably not "
                        "complex-step differentiable (abs, norm, min/max, comparisons, non-analytic functions): "
                        "give the Jacobian in closed form (Output(h, dim, jacobian=...)), or pass "
                        "complex_step=False to differentiate h by finite differences")
    s = FD2_STEP / max(1.0, float(np.max(np.abs(dq))))
    jdq_fd = (np.asarray(out.value(q + s * dq), float) - 2.0 * y + np.asarray(out.value(q - s * dq), float)) / s**2
    err = float(np.max(np.abs(jdq - jdq_fd)))
    if err > JDQ_TOL * (1.0 + float(np.max(np.abs(jdq_fd)))):
        raise SpecError(field, f"Jdot dq disagrees with the second difference of h along dq at q = "
                        f"{np.round(q, 4).tolist()} (largest difference {err:.3g}): check jdot_dq=")


def check_outputs(system: System, hierarchy: Hierarchy, x: np.ndarray) -> None:
    """Check every task's output at the state x and at two states near it (module docstring).

    Args:
        system: the system.
        hierarchy: the tasks.
        x: a state (2n,), e.g. the run's initial state.
    """
    x = system.check_state(x)
    q, dq = x[:system.n], x[system.n:]
    for task in hierarchy.tasks:
        for qs, dqs in _states(q, dq):
            check_output(system, task, qs, dqs)


#: the systems each hierarchy has been checked with (by identity; forgotten with the objects)
_CHECKED: weakref.WeakKeyDictionary[Hierarchy, weakref.WeakSet[System]] = weakref.WeakKeyDictionary()


def check_outputs_once(system: System, hierarchy: Hierarchy, x: np.ndarray) -> None:
    """:func:`check_outputs` the first time this hierarchy meets this system; nothing after that.

    Args:
        system: the system.
        hierarchy: the tasks.
        x: the state of the first check, (2n,) (already validated).
    """
    checked = _CHECKED.get(hierarchy)
    if checked is not None and system in checked:
        return
    check_outputs(system, hierarchy, x)
    _CHECKED.setdefault(hierarchy, weakref.WeakSet()).add(system)
