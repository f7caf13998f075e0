"""Writing a run to disk: ``trajectory.csv`` and ``summary.json`` (the CLI's output contract).

trajectory.csv columns: t, q0.., dq0.., u0.., y.TASK.K, yd.TASK.K (every task), V.TASK, step_time,
then the extension columns status and fallback.
summary.json keys: problem, controller, parameters, metrics {J, iae, effort, max_abs_u, time_to_halve},
timing {median_s, p95_s, p99_s, max_s}, failures, fallbacks, diverged, steps.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from .problem import Problem
from .simulate import Log


def timing(step_time: np.ndarray) -> dict:
    """Median and tails of the per-step wall time, excluding the first call (set-up, compilation)."""
    s = np.asarray(step_time[1:] if len(step_time) > 1 else step_time, dtype=float)
    if s.size == 0:
        return {"median_s": None, "p95_s": None, "p99_s": None, "max_s": None, "first_s": None}
    return {"median_s": float(np.median(s)), "p95_s": float(np.percentile(s, 95)),
            "p99_s": float(np.percentile(s, 99)), "max_s": float(np.max(s)),
            "first_s": float(step_time[0])}


def summarize(problem: Problem, log: Log, controller_options: dict | None = None) -> dict:
    """The summary of a run: what was run, with which parameters, and what it achieved."""
    p = problem.params
    weights = {t.name: t.weight for t in problem.hierarchy.tasks}
    steps = {name: s.step_times for name, s in problem.scenario.setpoints.items()}
    return {"problem": problem.name, "controller": log.controller,
            "parameters": _json_safe(p.as_dict()), "overridden": list(p.overridden),
            "controller_options": dict(controller_options or {}), "labels": problem.labels,
            "metrics": log.metrics(p["phi"], weights, steps), "timing": timing(log.step_time),
            "failures": int(log.failures), "fallbacks": int(log.fallbacks),
            "deadline_hits": int(log.deadline_hits),
            "diverged": bool(log.diverged), "steps": int(len(log.t)),
            "iterations": iteration_stats(log.iterations)}


def iteration_stats(iterations: list) -> dict:
    """Median and max of the iterations of each solved stage (SQP iterations per MPC level)."""
    out = {}
    depth = max((len(it) for it in iterations), default=0)
    for p in range(depth):
        vals = [it[p] for it in iterations if len(it) > p]
        out[f"level{p + 1}"] = {"median": float(np.median(vals)), "max": int(np.max(vals)), "steps": len(vals)}
    return out


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)           # JSON has no inf/nan: "inf" keeps the meaning readable
    return obj


def write_run(problem: Problem, log: Log, out: Path, controller_options: dict | None = None) -> dict:
    """Write ``out/trajectory.csv`` and ``out/summary.json``; return the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    n = log.nq
    header = ["t"] + [f"q{i}" for i in range(n)] + [f"dq{i}" for i in range(n)]
    header += [f"u{i}" for i in range(log.u.shape[1])]
    cols = [log.t[:, None], log.x, log.u]
    for name in log.y:
        m = log.y[name].shape[1]
        header += [f"y.{name}.{k}" for k in range(m)] + [f"yd.{name}.{k}" for k in range(m)]
        cols += [log.y[name], log.yd[name]]
    header += [f"V.{name}" for name in log.V] + ["step_time"]
    cols += [log.V[name][:, None] for name in log.V] + [log.step_time[:, None]]
    data = np.hstack(cols)
    with open(out / "trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header + ["status", "fallback"])
        for row, st, fb in zip(data, log.status, log.fallback):
            w.writerow([f"{v:.10g}" for v in row] + ["|".join(st), fb or ""])
    summary = summarize(problem, log, controller_options)
    (out / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2) + "\n")
    return summary
