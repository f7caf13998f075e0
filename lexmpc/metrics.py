"""Closed-loop metrics of a Log, by the rectangle rule at the control instants (u is held over dt).

J      = int phi |u|^2 + sum_i lambda_i |eta_i|^2 dt      over all tasks (62)
IAE_i  = int |y_i - y_d,i| dt
effort = int |u|^2 dt
max_abs_u_j = max_t |u_j(t)|
time to halve: for each set-point step at t_s, the first t >= t_s (before the next step) with
|e_i(t)| <= |e_i(t_s)| / 2, minus t_s; None when the error never halves or the step is < 1e-9;
steps after the end of the run are left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def time_to_halve(t: np.ndarray, err: np.ndarray, step_times: Sequence[float]) -> list[float | None]:
    """For each set-point step, the time until the error |e| first halves (None if it never does).

    Args:
        t: times, (K,).
        err: |e_i(t_k)|, (K,).
        step_times: the times of the steps.

    Returns:
        One entry per step that starts within the run.
    """
    out: list[float | None] = []
    if len(t) == 0:
        return out
    bounds = list(step_times) + [np.inf]
    for ts, te in zip(bounds[:-1], bounds[1:]):
        idx = np.nonzero((t >= ts - 1e-12) & (t < te - 1e-12))[0]
        if ts > t[-1] + 1e-12:
            break                     # the run ended before this step
        if idx.size == 0 or err[idx[0]] < 1e-9:
            out.append(None)
            continue
        hit = np.nonzero(err[idx] <= 0.5 * err[idx[0]])[0]
        out.append(float(t[idx[hit[0]]] - ts) if hit.size else None)
    return out


def compute_metrics(log: Any, phi: float, weights: dict[str, float], step_times: dict[str, list[float]]) -> dict:
    """The metrics of the module docstring for a :class:`lexmpc.Log` (or anything with its arrays).

    Args:
        log: the run (t, dt, u, y, yd, eta).
        phi: the input weight of J.
        weights: lambda_i of J per task.
        step_times: the set-point jumps per task (for the time to halve).

    Returns:
        ``{"J", "iae", "effort", "max_abs_u", "time_to_halve"}``.
    """
    dt = log.dt
    u2 = np.sum(log.u**2, axis=1)
    J = dt * float(np.sum(phi * u2 + sum(weights[name] * np.sum(eta**2, axis=1) for name, eta in log.eta.items())))
    iae, halve = {}, {}
    for name in log.y:
        err = np.linalg.norm(log.y[name] - log.yd[name], axis=1)
        iae[name] = dt * float(np.sum(err))
        if name in step_times:
            halve[name] = time_to_halve(log.t, err, step_times[name])
    return {"J": J, "iae": iae, "effort": dt * float(np.sum(u2)),
            "max_abs_u": np.max(np.abs(log.u), axis=0).tolist() if len(log.u) else [],
            "time_to_halve": halve}
