"""``lexmpc bench``: per-step compute time of the MPC modes on the case study, against a general NLP solver.

What it measures, in one process (timings exclude the first call, which builds and compiles):
- for each mode (default: realtime, converged): a closed loop of the cart-arm case study; per-step
  median, p95, p99 and max; J and IAE per task; the largest violation of the first-step CLF rows (level
  1) and of the priority rows (16) (level 2) recomputed from the log; the largest input-bound
  violation; fallbacks and deadline hits; the QP solver and where the SQP loop runs (Python, or C:
  the compiled SQP, with the mean time per step of its parts and of what is outside it); with the
  realtime mode compiled, the same mode on its Python loop beside it, as a closed loop of its own and
  stepped in turn with the compiled loop on the same states (:func:`interleaved`: the ratio a slow
  period of the machine does not bias);
- the reference: CasADi + IPOPT solving the same Algorithm 1 level problems (lexmpc/ipopt_reference.py,
  optional extra ``bench``) on states of the converged mode's closed loop, against the converged mode
  on the same states, each step cold (no shifted warm start, like IPOPT) and in the closed loop; the
  speed ratio and the largest difference of the inputs;
- growth: the realtime mode's per-step median over N in {10, 25, 50, 100} intervals (h = 0.02 s
  fixed, so T = N h): the default (the compiled loop, its QPs factored by a Riccati recursion), the
  compiled loop with the dense factorization, the Python loop on the condensed and on the sparse QP;
  over 2, 3 and 4 priority levels (the fourth: theta2); N = 100 and N = 25 also stepped in turn on the
  same states (their ratio unbiased by the machine's slow periods), with the time per QP iteration
  and the share of level solves whose line search stalled;
- parts: where the realtime mode's step on its Python loop goes (nominal rollout, linearization, QP,
  line search and restoration rollouts and merits, the rest), per step, with the compiled and with
  the numpy model numerics in the same run (and their ratio);
- the Panda (7 DOF) in the realtime mode: per-step timing and fallbacks over a closed loop (with
  the machine's speed just before and after it), the
  parts of its step with compiled and with numpy numerics, the same with the URDF's joint limits as
  barrier rows (what ``lexmpc run panda`` runs) and with velocity limits that bind at every joint
  along the horizon, in the rti mode its feedback latency, in the
  codegen mode its per-step timing, the realtime mode's Python loop (alone, and in turn), and the
  converged mode with the joint limits (its J against the realtime mode's);
- where limits bind: the point mass whose velocity limits bind along the horizon (:func:`binding_limits`:
  how its QPs and its safety filters' projections were answered, against the filters' slack QP alone);
- in the rti mode (any mode that prepares), the feedback latency (state to input) apart from the
  whole step, whose rest is the preparation of the next;
- with ``scenarios``: the realtime mode against converged over that many closed loops from different
  initial configurations, in the paper's formulation and with the input-rate term, and level 1's
  cost of both modes at the same states (lexmpc/experiments/optimality.py); with ``members`` > 1 each
  scenario also from copies of its initial state moved by 1e-9, whose spread of J is the loops' chaos;
- the machine's speed at the start, after the modes and at the end (:func:`speed_probe`: a fixed
  pure-Python loop), so that runs on a machine whose speed varies can be compared, and the flags the
  compiled model numerics are built with (``compile_flags``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers.base import Controller, Status, StepResult
from ..controllers.mpc.controller import LexMPC
from ..controllers.rows import first_step_rows
from ..exceptions import MissingExtraError
from ..model.compiled import build_flags, compiler
from ..problem.discovery import load_problem
from ..problem.problem import Problem
from ..simulation import Log
from ..tasks.hierarchy import Hierarchy
from ..tasks.kinds import Coordinate
from ..tasks.references import Constant, References
from ..tasks.task import Task
from ..tasks.taskspace import TaskSpace
from . import optimality
from .optimality import cost_per_step


def speed_probe(repeat: int = 3) -> float:
    """Seconds for a fixed pure-Python loop of 300 000 multiply-adds, the median of ``repeat``: how fast
    the machine runs Python at this moment (about 0.015 s on this 2-core machine in a quiet period).
    """
    def once() -> float:
        t0, acc = time.perf_counter(), 0
        for i in range(300_000):
            acc += i * i
        return time.perf_counter() - t0
    return float(np.median([once() for _ in range(repeat)]))


def stats(times: Sequence[float] | np.ndarray) -> dict:
    """Median, p95, p99 and max of step times [s], in milliseconds."""
    s = np.asarray(times, dtype=float)
    return {"median_ms": 1e3 * float(np.median(s)), "p95_ms": 1e3 * float(np.percentile(s, 95)),
            "p99_ms": 1e3 * float(np.percentile(s, 99)), "max_ms": 1e3 * float(np.max(s)), "steps": int(s.size)}


def row_violations(problem: Problem, log: Log) -> dict:
    """Largest violation, relative to 1 + |rhs|, of the level-1 CLF rows by the applied input and of
    the priority rows (16) of level 2 against level 1's input, over every step of ``log``.
    """
    _, refs = problem.scenario.validated(problem.system, problem.hierarchy)
    clf, prio = 0.0, 0.0
    for k in range(len(log.t)):
        levels = log.results[k].levels
        if not levels or levels[0].u0 is None:
            continue
        ts = TaskSpace(problem.system, problem.hierarchy, log.t[k], log.x[k], refs.at(log.t[k]))
        r1 = first_step_rows(ts, problem.hierarchy, 1, None)
        clf = max(clf, float(np.max((r1.Gh @ log.u[k] - r1.hh) / (1 + np.abs(r1.hh)))))
        if len(problem.hierarchy.levels) > 2 and len(levels) > 1 and levels[1].u0 is not None:
            r2 = first_step_rows(ts, problem.hierarchy, 2, levels[0].u0)
            prio = max(prio, float(np.max((r2.Gh @ log.u[k] - r2.hh) / (1 + np.abs(r2.hh)))))
    return {"clf_rows": max(clf, 0.0), "priority_rows": max(prio, 0.0)}


def closed_loop(problem: Problem, mode: str, configure: Callable[[LexMPC], None] | None = None,
                **options: Any) -> tuple[dict, Log, LexMPC]:
    """A closed loop of the MPC in ``mode`` on ``problem``, and its figures; ``configure`` is applied to
    the MPC before it runs.
    """
    mpc = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode=mode, **options)
    if configure is not None:
        configure(mpc)
    qp_counts: dict[str, int] = {}
    compiled_parts = _time_compiled_sqp(mpc, qp_counts)
    log = problem.simulate(mpc, progress=False)
    w = {t.name: t.cost_weight for t in problem.hierarchy.tasks}
    m = log.metrics(problem.params["phi"], w)
    lo, hi = problem.system.input_bounds()
    inst = cost_per_step(problem, log)
    marks = [s for s in (1.0, 2.0, 4.0, 6.0, 8.0, 10.0) if s <= log.t[-1] + log.dt + 1e-9]
    J_at = {f"{s:g}": float(np.sum(inst[:int(round(s / log.dt))])) for s in marks}
    out = {"mode": mode, "timing": stats(log.step_time[1:]), "latency": stats(log.latency[1:]),
           "prepared_levels": int(log.prepared_levels), "J": m["J"], "J_at_s": J_at, "iae": m["iae"],
           "violations": {**row_violations(problem, log),
                          "input_bounds": float(max(np.max(log.u - hi), np.max(lo - log.u), 0.0))},
           "fallbacks": int(log.fallbacks), "failures": int(log.failures),
           "deadline_hits": int(log.deadline_hits),
           "sqp_iterations_median": [float(np.median([it[p] for it in log.iterations if len(it) > p]))
                                     for p in range(len(mpc.levels))],
           "level_sqp": mpc.level_sqp, "qp": f"{mpc.info()['qp_solver']} ({mpc.info()['qp_path']})"}
    if compiled_parts:
        steps = max(len(log.t), 1)
        out["compiled_sqp_ms_per_step"] = {k: 1e3 * v / steps for k, v in compiled_parts.items()}
        out["compiled_sqp_ms_per_step"]["outside the compiled SQP"] = \
            1e3 * float(np.sum(log.step_time)) / steps - out["compiled_sqp_ms_per_step"]["compiled SQP (whole call)"]
        out["compiled_sqp_qps"] = dict(qp_counts)
    return out, log, mpc


class Interleaved(Controller):
    """Steps two controllers on the same states, in turn first, and applies the first's input; keeps
    each one's step time and the input difference at every step (:func:`interleaved`).
    """

    name = "mpc"

    def __init__(self, applied: Controller, other: Controller):
        self.applied, self.other = applied, other
        self.times: tuple[list[float], list[float]] = ([], [])
        #: max |u_applied - u_other| at each step
        self.differences: list[float] = []
        #: each one's level solves, and those whose line search found no decrease (Status.STALLED)
        self.solves, self.stalled = [0, 0], [0, 0]

    def reset(self) -> None:
        """Reset both controllers."""
        self.applied.reset()
        self.other.reset()

    def step(self, t: float, x: np.ndarray, references: References) -> StepResult:
        """Both controllers' steps at (t, x), in alternating order; the applied one's result."""
        order = (0, 1) if len(self.times[0]) % 2 == 0 else (1, 0)
        results: list[Any] = [None, None]
        for i in order:
            t0 = time.perf_counter()
            results[i] = (self.applied, self.other)[i].step(t, x, references)
            self.times[i].append(time.perf_counter() - t0)
            self.solves[i] += len(results[i].levels)
            self.stalled[i] += sum(lv.status is Status.STALLED for lv in results[i].levels)
        self.differences.append(float(np.max(np.abs(results[0].u - results[1].u))))
        return results[0]

    @property
    def difference(self) -> float:
        """The largest input difference over the steps so far."""
        return max(self.differences, default=0.0)


def interleaved(problem: Problem, **options: Any) -> dict:
    """The realtime mode's compiled SQP loop and its Python loop (``compiled_sqp=False``) stepped in turn
    on the states of the compiled loop's closed loop, so that a slow period of the machine slows both:
    each one's step times, the ratio of their medians, the largest input difference.
    """
    def mpc(**extra: Any) -> LexMPC:
        return LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime",
                      **options, **extra)

    fast = mpc()
    both = Interleaved(fast, mpc(compiled_sqp=False))
    problem.simulate(both, progress=False)
    compiled, python = (stats(t[1:]) for t in both.times)
    return {"compiled": compiled, "python": python, "ratio_of_medians": python["median_ms"] / compiled["median_ms"],
            "max_abs_u_difference": both.difference, "level_sqp": fast.level_sqp}


def interleaved_growth(duration: float, N: int = 100, base: int = 25) -> dict:
    """The realtime mode at N and at ``base`` intervals (h = 0.02 s, the mode's default QP) stepped in
    turn on the states of the ``base`` loop's closed loop: each one's median step and their ratio, which
    a slow period of the machine, slowing both, does not bias as it does two loops run one after the other;
    with the compiled loop also the time of its QP iterations (linearization, condensing or factorization,
    and the QP: level_sqp.c's own timers) per QP and their ratio, and the share of level solves that
    stalled (a line search that found no decrease: the level keeps its warm start after one QP).
    """
    problem = load_problem("cart-arm", {"duration": duration})

    def mpc(n: int) -> LexMPC:
        return LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime",
                      horizon=0.02 * n, intervals=n)

    small_mpc, large_mpc = mpc(base), mpc(N)
    counts: list[dict[str, int]] = [{}, {}]
    times = [_time_compiled_sqp(m, c) for m, c in zip((small_mpc, large_mpc), counts)]
    both = Interleaved(small_mpc, large_mpc)
    problem.simulate(both, progress=False)
    small, large = (stats(t[1:]) for t in both.times)
    out = {"N": N, "base": base, "median_ms": large["median_ms"], "base_median_ms": small["median_ms"],
           "ratio": large["median_ms"] / small["median_ms"],
           "stalled_fraction": both.stalled[1] / max(both.solves[1], 1),
           "base_stalled_fraction": both.stalled[0] / max(both.solves[0], 1)}
    qps = [sum(c.values()) for c in counts]
    if qps[0] and qps[1]:                                     # the compiled loop: its QP iterations
        per_qp = [1e3 * (t["linearization and condensing"] + t["DAQP"]) / q for t, q in zip(times, qps)]
        out.update({"ms_per_qp": per_qp[1], "base_ms_per_qp": per_qp[0], "ratio_per_qp": per_qp[1] / per_qp[0],
                    "qps_per_step": qps[1] / len(both.times[1]),
                    "base_qps_per_step": qps[0] / len(both.times[0])})
    return out


def _time_compiled_sqp(mpc: LexMPC, counts: dict[str, int] | None = None) -> dict[str, float]:
    """With the compiled SQP, a dict that fills with the time [s] of its calls and of their parts as the
    closed loop runs (level_sqp.c times them); empty otherwise. ``counts``, when given, counts its QPs
    by how they were answered: ``counts["on a working set"]`` and ``counts["whole (DAQP)"]``, and of the
    first ``counts["of those, condensed first"]``, where the Riccati path's answer failed its check.
    """
    totals: dict[str, float] = {}
    for level in mpc.levels:
        native = level.native
        if native is None:
            continue
        solve = native.solve

        def timed(*args: Any, _solve: Callable = solve, _native: Any = native, **kwargs: Any) -> Any:
            t0 = time.perf_counter()
            result = _solve(*args, **kwargs)
            totals["compiled SQP (whole call)"] = totals.get("compiled SQP (whole call)", 0.0) + \
                time.perf_counter() - t0
            for name, v in zip(("linearization and condensing", "DAQP", "line search"), _native.parts):
                totals[name] = totals.get(name, 0.0) + v
            if counts is not None:
                counts["on a working set"] = counts.get("on a working set", 0) + _native.qp_counts[0]
                counts["whole (DAQP)"] = counts.get("whole (DAQP)", 0) + _native.qp_counts[1]
                counts["of those, condensed first"] = counts.get("of those, condensed first", 0) + \
                    _native.qp_condensed
            return result

        native.solve = timed                 # type: ignore[method-assign]
    return totals


def reference(problem: Problem, log: Log, every: int) -> dict:
    """IPOPT against the converged mode on the same states (every ``every``-th of the closed loop)."""
    from .ipopt_reference import IpoptLexMPC
    try:
        ipopt = IpoptLexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"])
    except MissingExtraError as exc:
        return {"skipped": str(exc)}
    refs = problem.references()
    cold = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="converged",
                  shift_warm_start=False)
    idx = list(range(1, len(log.t), every))
    t_ip, t_cold, du = [], [], []
    ipopt.plan(log.t[0], log.x[0], refs)                       # first calls build and compile
    cold.step(log.t[0], log.x[0], refs)
    for k in idx:
        t0 = time.perf_counter()
        plan = ipopt.plan(log.t[k], log.x[k], refs)
        t_ip.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = cold.step(log.t[k], log.x[k], refs)
        t_cold.append(time.perf_counter() - t0)
        du.append(float(np.max(np.abs(plan.u - res.u))))
    warm = np.asarray(log.step_time)[idx]
    return {"states": len(idx), "ipopt": stats(t_ip), "converged_cold": stats(t_cold),
            "converged_closed_loop": stats(warm),
            "ratio_ipopt_over_converged_cold": float(np.median(t_ip) / np.median(t_cold)),
            "ratio_ipopt_over_converged_closed_loop": float(np.median(t_ip) / np.median(warm)),
            "max_abs_u_difference_cold": float(np.max(du))}


def hierarchy_with_levels(problem: Problem, k: int) -> Hierarchy:
    """The case study's hierarchy cut to k levels (2 or 3), or with theta2 as a fourth level."""
    h = problem.hierarchy
    levels = [list(lv) for lv in h.levels[:k]]
    if k == 4:
        levels.append([Task("theta2", Coordinate(problem.system, 2), clf_epsilon=4.0, cost_weight=50.0,
                            slack_weight=1e3)])
    return Hierarchy(levels)


def growth(duration: float) -> dict:
    """The realtime mode's median step over N and over the number of levels: its default (the compiled
    loop, its QPs factored by a Riccati recursion), the compiled loop with the dense factorization
    (``dense``), and the Python loop on the condensed (DAQP) and on the sparse (OSQP) QP.
    """
    out: dict[str, Any] = {"intervals": [], "levels": []}
    variants = (("condensed", {"condensed": True, "compiled_sqp": False}), ("sparse", {"condensed": False}),
                ("dense", {"qp_factorization": "dense"}))
    for N in (10, 25, 50, 100):
        row: dict[str, Any] = {"N": N}
        for qp, options in variants:
            problem = load_problem("cart-arm", {"duration": duration})
            res, _, _ = closed_loop(problem, "realtime", horizon=0.02 * N, intervals=N, **options)
            row[qp] = {"median_ms": res["timing"]["median_ms"], "p99_ms": res["timing"]["p99_ms"]}
        problem = load_problem("cart-arm", {"duration": duration})
        res, _, _ = closed_loop(problem, "realtime", horizon=0.02 * N, intervals=N)
        row["median_ms"], row["p99_ms"] = res["timing"]["median_ms"], res["timing"]["p99_ms"]
        out["intervals"].append(row)
    for k in (2, 3, 4):
        problem = load_problem("cart-arm", {"duration": duration})
        problem.hierarchy = hierarchy_with_levels(problem, k)
        if k == 4:
            q0 = problem.scenario.q0
            problem.scenario.setpoints = {**problem.scenario.setpoints, "theta2": Constant([q0[2]])}
        if k == 2:
            problem.scenario.setpoints = {n: s for n, s in problem.scenario.setpoints.items() if n != "theta1"}
        res, _, mpc = closed_loop(problem, "realtime")
        out["levels"].append({"levels": k, "mpc_levels": len(mpc.levels), "median_ms": res["timing"]["median_ms"],
                              "p99_ms": res["timing"]["p99_ms"]})
    base = {r["N"]: r["median_ms"] for r in out["intervals"]}
    out["ratio_N100_over_N25"] = base[100] / base[25]
    out["interleaved"] = interleaved_growth(duration)
    for qp, _ in variants:
        by_n = {r["N"]: r[qp]["median_ms"] for r in out["intervals"]}
        out[f"ratio_N100_over_N25_{qp}"] = by_n[100] / by_n[25]
    return out


#: the parts of a step :func:`parts` times: (name, module path, attribute) of the functions wrapped
PARTS = (("nominal rollout", "lexmpc.controllers.mpc.controller", "LexMPC.nominal_plan"),
         ("linearization", "lexmpc.controllers.mpc.level_nlp", "LevelNLP.linearize"),
         ("QP (sparse)", "lexmpc.controllers.mpc.level_qp", "LevelQP.solve"),
         ("QP (condensed)", "lexmpc.controllers.mpc.condensed_qp", "CondensedLevelQP.solve"),
         ("rollouts (line search, restoration, warm starts)", "lexmpc.controllers.mpc.level_nlp", "LevelNLP.rollout"),
         ("merit (costs, terminal values)", "lexmpc.controllers.mpc.level_nlp", "LevelNLP.stage_cost"),
         ("merit (costs, terminal values)", "lexmpc.controllers.mpc.level_nlp", "LevelNLP.terminal_values"))


def parts(duration: float, problem_name: str = "cart-arm", **options: Any) -> dict:
    """Median time per step [ms] of each part of the realtime mode's step on its Python SQP loop
    (:data:`PARTS`; the compiled loop's parts are its own timers, ``compiled_sqp_ms_per_step``), and
    of the whole step, over a closed loop of ``problem_name`` (the case study by default). The parts
    are timed by wrapping the functions (a few microseconds of overhead per call); nested calls count
    once, in the outer part.
    """
    import importlib
    problem = load_problem(problem_name, {"duration": duration})
    mpc = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime",
                 compiled_sqp=False, **options)
    spent: dict[str, float] = {}
    depth = [0]
    saved = []

    def timed(name: str, fn: Callable) -> Callable:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if depth[0]:
                return fn(*args, **kwargs)
            depth[0] += 1
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
                depth[0] -= 1
        return wrapper

    for name, module, attr in PARTS:
        owner: Any = importlib.import_module(module)
        *path, last = attr.split(".")
        for p in path:
            owner = getattr(owner, p)
        saved.append((owner, last, getattr(owner, last)))
        setattr(owner, last, timed(name, getattr(owner, last)))
    per_step: list[dict[str, float]] = []
    totals: list[float] = []
    step = mpc.step

    def counted(t: float, x: np.ndarray, refs: Any) -> Any:
        spent.clear()
        t0 = time.perf_counter()
        res = step(t, x, refs)
        totals.append(time.perf_counter() - t0)
        per_step.append(dict(spent))
        return res

    mpc.step = counted                           # type: ignore[method-assign,assignment]
    try:
        problem.simulate(mpc, progress=False)
    finally:
        for owner, last, fn in saved:
            setattr(owner, last, fn)
    names = list(dict.fromkeys(name for name, _, _ in PARTS))
    out = {name: 1e3 * float(np.median([p.get(name, 0.0) for p in per_step[1:]])) for name in names}
    out = {k: v for k, v in out.items() if v > 0.0}
    out["whole step"] = 1e3 * float(np.median(totals[1:]))
    out["rest"] = out["whole step"] - sum(v for k, v in out.items() if k != "whole step")
    return {"median_ms": out, "numerics": mpc.numerics, "qp": f"{mpc.solver.name} ({mpc.solver.path})"}


#: the Panda's velocity limits [rad/s] in the bench's loop where they bind (the URDF's: 2.175-2.61)
BINDING_DQ_MAX = 0.05


def panda(duration: float) -> dict:
    """The Panda in the realtime mode: per-step timing, fallbacks and what it computed with."""
    try:
        problem = load_problem("panda", {"duration": duration})
    except MissingExtraError as exc:
        return {"skipped": str(exc)}
    rate_weight = problem.params.get("rate_weight", 0.0)
    before = speed_probe()
    res, _, mpc = closed_loop(problem, "realtime", rate_weight=rate_weight)
    probes = {"before": before, "after_realtime": speed_probe()}     # the machine's speed around that loop
    rti, _, _ = closed_loop(load_problem("panda", {"duration": duration}), "rti", rate_weight=rate_weight)
    limited = load_problem("panda", {"duration": duration})
    lim, _, _ = closed_loop(limited, "realtime", rate_weight=rate_weight, barriers=limited.barriers)
    limited = load_problem("panda", {"duration": duration})
    lim["interleaved"] = interleaved(limited, rate_weight=rate_weight, barriers=limited.barriers)
    limited = load_problem("panda", {"duration": duration})
    conv, _, _ = closed_loop(limited, "converged", rate_weight=rate_weight, barriers=limited.barriers)
    lim["converged"] = {k: conv[k] for k in ("timing", "fallbacks", "failures", "J", "level_sqp")}
    lim["J_ratio_realtime_over_converged"] = lim["J"] / conv["J"]
    # velocity limits of 0.05 rad/s, which bind at every joint along the horizon (hundreds of rows active)
    tight = load_problem("panda", {"duration": duration, "dq_max": [BINDING_DQ_MAX] * 7})
    binding, binding_log, _ = closed_loop(tight, "realtime", rate_weight=rate_weight, barriers=tight.barriers)
    binding["dq_max"] = BINDING_DQ_MAX
    binding["max_abs_dq"] = float(np.max(np.abs(binding_log.x[:, tight.system.n:])))
    cg, _, _ = closed_loop(load_problem("panda", {"duration": duration}), "codegen", rate_weight=rate_weight)
    py, _, _ = closed_loop(load_problem("panda", {"duration": duration}), "realtime", rate_weight=rate_weight,
                           compiled_sqp=False)
    py["interleaved"] = interleaved(load_problem("panda", {"duration": duration}), rate_weight=rate_weight)
    keys = ("timing", "fallbacks", "failures", "J")
    return {"timing": res["timing"], "fallbacks": res["fallbacks"], "failures": res["failures"], "J": res["J"],
            "speed_probe_s": probes, "numerics": mpc.numerics, "numerics_reason": mpc.numerics_reason,
            "qp": res["qp"], "level_sqp": res["level_sqp"],
            "python_sqp": {k: py[k] for k in (*keys, "interleaved")},
            "rti": {k: rti[k] for k in ("timing", "latency", "prepared_levels", "fallbacks", "failures", "J")},
            "joint_limits": {k: lim[k] for k in (*keys, "level_sqp", "interleaved", "compiled_sqp_ms_per_step",
                                                 "converged", "J_ratio_realtime_over_converged") if k in lim},
            "joint_limits_binding": {k: binding[k] for k in (*keys, "level_sqp", "compiled_sqp_ms_per_step",
                                                              "compiled_sqp_qps", "dq_max", "max_abs_dq")
                                     if k in binding},
            "codegen": {k: cg[k] for k in (*keys, "level_sqp", "qp", "compiled_sqp_ms_per_step") if k in cg},
            "parts": {"compiled": parts(duration, "panda", rate_weight=rate_weight),
                      "numpy": parts(duration, "panda", rate_weight=rate_weight, compiled=False)}}


def binding_limits(duration: float) -> dict:
    """The point mass with velocity limits (0.3 m/s) that bind along the horizon, in the realtime mode:
    per-step timing, how the compiled SQP's QPs were answered, and the safety filters' projections
    (the nominal rollout's and level 1's warm start's: exact by DAQP, or left to the slack QP); and the
    same closed loop, run after it, with every projection sent to the slack QP (``nearest_first=False``).
    """
    def loop(nearest: bool) -> dict:
        problem = load_problem("point-mass", {"dq_max": [0.3, 0.3], "duration": duration})

        def configure(mpc: LexMPC) -> None:
            for f in _filters(mpc):
                f.nearest_first = nearest
        res, _, mpc = closed_loop(problem, "realtime", configure, rate_weight=problem.params.get("rate_weight", 0.0),
                                  barriers=problem.barriers)
        exact = sum(f.nearest_solves for f in _filters(mpc))
        res["projections"] = {"exact (DAQP)": exact, "slack QP": sum(f.projections for f in _filters(mpc)) - exact}
        return res
    exact, slack = loop(True), loop(False)
    keys = ("timing", "fallbacks", "failures", "J", "level_sqp", "compiled_sqp_ms_per_step", "compiled_sqp_qps",
            "projections")
    return {"exact_projection": {k: exact[k] for k in keys if k in exact},
            "slack_qp_only": {k: slack[k] for k in keys if k in slack},
            "ratio_of_medians": slack["timing"]["median_ms"] / exact["timing"]["median_ms"]}


def _filters(mpc: LexMPC) -> list:
    """The MPC's safety filters: the nominal rollout's and level 1's warm start's (those it has)."""
    return [f for f in (mpc.warm_law.filter, mpc.levels[0].warm_filter if mpc.levels else None) if f is not None]


def run(duration: float = 4.0, modes: Sequence[str] = ("realtime", "converged"), with_reference: bool = True,
        with_growth: bool = True, growth_duration: float = 1.0, every: int = 5, out: Path | None = None,
        echo: Callable[[str], None] = print, with_parts: bool = True, panda_duration: float = 5.0,
        scenarios: int = 0, scenario_duration: float = 10.0, members: int = 1) -> dict:
    """The benchmark (module docstring); writes its figures as JSON to ``out`` and returns them."""
    flags = " ".join(build_flags()) if compiler() else "none (no C compiler, or LEXMPC_COMPILE=0)"
    results: dict[str, Any] = {"problem": "cart-arm", "duration_s": duration, "modes": {},
                               "speed_probe_s": {"start": speed_probe()}, "compile_flags": flags}
    echo(f"compiled model numerics built with: {results['compile_flags']}")
    if with_parts:
        results["parts"] = {"compiled": parts(duration), "numpy": parts(duration, compiled=False)}
        for kind, prof in results["parts"].items():
            echo(f"parts of a realtime step ({kind} numerics: {prof['numerics']}, QP {prof['qp']}), median ms: "
                 + ", ".join(f"{k} {v:.2f}" for k, v in prof["median_ms"].items()))
        whole = {k: v["median_ms"]["whole step"] for k, v in results["parts"].items()}
        results["parts"]["ratio_numpy_over_compiled"] = whole["numpy"] / whole["compiled"]
        echo(f"numpy / compiled numerics, whole step: {results['parts']['ratio_numpy_over_compiled']:.2f}x")
    logs = {}
    for mode in modes:
        problem = load_problem("cart-arm", {"duration": duration})
        res, log, _ = closed_loop(problem, mode)
        results["modes"][mode] = res
        logs[mode] = (problem, log)
        t = res["timing"]
        echo(f"{mode:>10}: median {t['median_ms']:7.2f} ms, p95 {t['p95_ms']:7.2f}, p99 {t['p99_ms']:7.2f}, "
             f"max {t['max_ms']:7.2f}; J {res['J']:.3f}; rows {res['violations']['clf_rows']:.1e}/"
             f"{res['violations']['priority_rows']:.1e}; fallbacks {res['fallbacks']}, deadline hits "
             f"{res['deadline_hits']}; QP {res['qp']}, SQP loop in {res['level_sqp']}")
        if "compiled_sqp_ms_per_step" in res:
            echo(f"{'':>10}  the compiled SQP, mean ms per step: "
                 + ", ".join(f"{k} {v:.3f}" for k, v in res["compiled_sqp_ms_per_step"].items()))
        if res["prepared_levels"]:
            lat = res["latency"]
            echo(f"{'':>10}  feedback latency (state to input; the preparation follows the input): median "
                 f"{lat['median_ms']:7.2f} ms, p95 {lat['p95_ms']:7.2f}, p99 {lat['p99_ms']:7.2f}, max "
                 f"{lat['max_ms']:7.2f}; {res['prepared_levels']} prepared level solves")
    if "realtime" in modes and results["modes"]["realtime"]["level_sqp"] == "c":
        # the same mode on its Python SQP loop: the reference the compiled loop is measured against
        res, _, _ = closed_loop(load_problem("cart-arm", {"duration": duration}), "realtime", compiled_sqp=False)
        results["python_sqp"] = res
        ratio = res["timing"]["median_ms"] / results["modes"]["realtime"]["timing"]["median_ms"]
        res["ratio_over_compiled"] = ratio
        t = res["timing"]
        echo(f"{'realtime':>10}, SQP in Python: median {t['median_ms']:7.2f} ms, p99 {t['p99_ms']:7.2f} "
             f"({ratio:.1f}x the compiled loop's median); J {res['J']:.3f}; rows "
             f"{res['violations']['clf_rows']:.1e}/{res['violations']['priority_rows']:.1e}")
        res["interleaved"] = inter = interleaved(load_problem("cart-arm", {"duration": duration}))
        echo(f"{'':>10}  stepped in turn on the same states: compiled {inter['compiled']['median_ms']:.2f} ms, "
             f"Python {inter['python']['median_ms']:.2f} ms median ({inter['ratio_of_medians']:.1f}x); largest "
             f"input difference {inter['max_abs_u_difference']:.1e}")
    results["speed_probe_s"]["after_modes"] = speed_probe()
    if "converged" in results["modes"]:
        Jc = results["modes"]["converged"]["J"]
        for res in results["modes"].values():
            res["J_relative_to_converged"] = res["J"] / Jc - 1.0
    if with_reference and "converged" in logs:
        problem, log = logs["converged"]
        results["reference"] = ref = reference(problem, log, every)
        if "skipped" in ref:
            echo(f"reference: skipped: {ref['skipped']}")
        else:
            echo(f"reference (IPOPT, {ref['states']} states): median {ref['ipopt']['median_ms']:.2f} ms; converged "
                 f"mode cold {ref['converged_cold']['median_ms']:.2f} ms (IPOPT / converged = "
                 f"{ref['ratio_ipopt_over_converged_cold']:.2f}x), in the closed loop "
                 f"{ref['converged_closed_loop']['median_ms']:.2f} ms "
                 f"({ref['ratio_ipopt_over_converged_closed_loop']:.2f}x); max |u difference| "
                 f"{ref['max_abs_u_difference_cold']:.1e}")
    if with_growth:
        results["growth"] = g = growth(growth_duration)
        echo("growth (realtime): " + ", ".join(f"N={r['N']}: {r['median_ms']:.2f} ms" for r in g["intervals"])
             + f"; N=100 / N=25 = {g['ratio_N100_over_N25']:.2f}")
        gi = g["interleaved"]
        echo(f"growth (realtime), N=100 and N=25 stepped in turn on the same states: {gi['median_ms']:.2f} and "
             f"{gi['base_median_ms']:.2f} ms median, N=100 / N=25 = {gi['ratio']:.2f}; level solves stalled "
             f"{100 * gi['stalled_fraction']:.0f}% and {100 * gi['base_stalled_fraction']:.0f}%")
        if "ratio_per_qp" in gi:
            echo(f"{'':>18}per QP iteration (linearization, factorization, QP): {gi['ms_per_qp']:.3f} and "
                 f"{gi['base_ms_per_qp']:.3f} ms, N=100 / N=25 = {gi['ratio_per_qp']:.2f}")
        for qp in ("condensed", "sparse", "dense"):
            echo(f"growth (realtime, {qp} QP): " + ", ".join(f"N={r['N']}: {r[qp]['median_ms']:.2f} ms"
                                                         for r in g["intervals"])
                 + f"; N=100 / N=25 = {g[f'ratio_N100_over_N25_{qp}']:.2f}")
        echo("growth (realtime): " + ", ".join(f"{r['levels']} levels: {r['median_ms']:.2f} ms" for r in g["levels"]))
    if panda_duration > 0:
        results["panda"] = pr = panda(panda_duration)
        if "skipped" in pr:
            echo(f"panda: skipped: {pr['skipped']}")
        else:
            t = pr["timing"]
            sp = pr["speed_probe_s"]
            echo(f"panda (realtime, {pr['numerics']} numerics, QP {pr['qp']}, SQP loop in {pr['level_sqp']}): median "
                 f"{t['median_ms']:.2f} ms, p99 {t['p99_ms']:.2f}, max {t['max_ms']:.2f}; fallbacks {pr['fallbacks']} "
                 f"(machine speed before {sp['before']:.3f} s, after {sp['after_realtime']:.3f} s)")
            py = pr["python_sqp"]
            inter = py["interleaved"]
            echo(f"panda (realtime, SQP in Python): median {py['timing']['median_ms']:.2f} ms, p99 "
                 f"{py['timing']['p99_ms']:.2f}; fallbacks {py['fallbacks']}; stepped in turn with the compiled "
                 f"loop: {inter['python']['median_ms']:.2f} against {inter['compiled']['median_ms']:.2f} ms "
                 f"({inter['ratio_of_medians']:.1f}x)")
            r, lat = pr["rti"], pr["rti"]["latency"]
            echo(f"panda (rti): step median {r['timing']['median_ms']:.2f} ms; feedback latency median "
                 f"{lat['median_ms']:.2f} ms, p99 {lat['p99_ms']:.2f}; fallbacks {r['fallbacks']}")
            jl = pr["joint_limits"]
            inter = jl["interleaved"]
            echo(f"panda (realtime, the URDF's joint limits as barrier rows, SQP loop in {jl['level_sqp']}): median "
                 f"{jl['timing']['median_ms']:.2f} ms, p99 {jl['timing']['p99_ms']:.2f}; fallbacks {jl['fallbacks']}; "
                 f"stepped in turn with the Python loop: {inter['compiled']['median_ms']:.2f} against "
                 f"{inter['python']['median_ms']:.2f} ms ({inter['ratio_of_medians']:.1f}x), largest input "
                 f"difference {inter['max_abs_u_difference']:.1e}")
            cv = jl["converged"]
            echo(f"panda (converged, the same joint limits, SQP loop in {cv['level_sqp']}): median "
                 f"{cv['timing']['median_ms']:.2f} ms; fallbacks {cv['fallbacks']}; J realtime / converged "
                 f"{jl['J']:.3f} / {cv['J']:.3f} = {jl['J_ratio_realtime_over_converged']:.4f}")
            jb = pr["joint_limits_binding"]
            qps = jb.get("compiled_sqp_qps", {})
            echo(f"panda (realtime, velocity limits of {jb['dq_max']:g} rad/s that bind, |dq| up to "
                 f"{jb['max_abs_dq']:.3f}): median {jb['timing']['median_ms']:.2f} ms, p99 "
                 f"{jb['timing']['p99_ms']:.2f}; fallbacks {jb['fallbacks']}"
                 + ("; QPs " + ", ".join(f"{k} {v}" for k, v in qps.items()) if qps else ""))
            cg = pr["codegen"]
            echo(f"panda (codegen, SQP loop in {cg['level_sqp']}, QP {cg['qp']}): median "
                 f"{cg['timing']['median_ms']:.2f} ms, p99 {cg['timing']['p99_ms']:.2f}; fallbacks {cg['fallbacks']}")
            for kind, prof in pr["parts"].items():
                echo(f"panda, parts of a realtime step ({kind} numerics: {prof['numerics']}), median ms: "
                     + ", ".join(f"{k} {v:.2f}" for k, v in prof["median_ms"].items()))
    if panda_duration > 0:
        results["binding_limits"] = bl = binding_limits(min(2.0, panda_duration))
        for key, r in (("exact projection", bl["exact_projection"]), ("slack QP only", bl["slack_qp_only"])):
            t = r["timing"]
            echo(f"point mass, velocity limits binding (realtime, filters: {key}): median {t['median_ms']:.2f} ms, "
                 f"p99 {t['p99_ms']:.2f}; fallbacks {r['fallbacks']}; projections " + ", ".join(
                     f"{k} {v}" for k, v in r["projections"].items())
                 + ("; QPs " + ", ".join(f"{k} {v}" for k, v in r["compiled_sqp_qps"].items())
                    if "compiled_sqp_qps" in r else ""))
        echo(f"{'':>10}  slack QP only / exact projection, median: {bl['ratio_of_medians']:.1f}x")
    if scenarios > 0:
        results["optimality"] = []
        for w in optimality.RATE_WEIGHTS:
            def progress(line: str, w: float = w) -> None:
                echo(f"rate_weight {w:g}, {line}")
            r = optimality.run("realtime", scenarios, scenario_duration, w, echo=progress, members=members)
            results["optimality"].append(r)
            echo(optimality.summary_line(r))
    results["speed_probe_s"]["end"] = speed_probe()
    echo("machine speed (a fixed Python loop, lower is faster): "
         + ", ".join(f"{k.replace('_', ' ')} {v:.3f} s" for k, v in results["speed_probe_s"].items()))
    if out is not None:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(results, indent=2) + "\n")
        echo(f"wrote {out}")
    return results
