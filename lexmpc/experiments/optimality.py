"""How far a fast MPC mode is from the converged one: over many closed loops, and at the same states.

The closed loops of the case study are chaotic (the SQP's discrete decisions amplify rounding), so
one closed loop's J says little about a mode: two runs that differ by 1e-13 part ways within seconds.
This module measures a mode against ``converged`` in two ways that do not rest on one loop:

- **closed loops over scenarios**: J (62) of both modes over ``scenarios`` closed loops, from the
  default initial state and from initial configurations drawn around it (the set-points are relative
  to y(x(0)), so each scenario is the same manoeuvre from elsewhere); the ratio J_mode / J_converged of
  each, its mean, spread and range, and the same over the first second (the set-point transient);
- **the same states**: the mode stepped on the states of the converged closed loop (each step told
  the input converged applied before it, for the rate terms), and level 1's cost (17) of both modes'
  level-1 plans at each state,

      J_1(U) = h sum_k phi |u_k|^2 + h sum_{k>=1} sum_i lambda_i |eta_i(x_k)|^2 (+ rate cost) + slack cost,

  evaluated by one level NLP. Level 1's constraints at a state are the same in every mode (its
  first-step rows at x(t), its terminal bounds from the nominal rollout), so both plans are feasible
  points of one problem and the gap J_1(U_mode) / J_1(U_converged) - 1 is the mode's suboptimality
  there (negative where the mode found a better local optimum). Lower levels' problems depend on the
  plans above, so they are not compared.

Over the scenarios the ratio's mean comes with its 95% confidence interval (Student's t over the
scenarios, :func:`ratio_statistics`), and the pooled ratio sum J_mode / sum J_converged is kept: the
closed loops are chaotic, so a target such as "within 1% of converged" is a statement about that
mean, measured to the width of the interval, not about one loop.

With ``members`` > 1 each scenario is also run from ``members - 1`` copies of its initial
configuration moved by about :data:`PERTURBATION` (1e-9 rad or m): how far a mode's J moves under such
a move is the loop's own chaos, the floor below which no comparison of two closed loops means
anything. The ratio of the two modes' J averaged over a scenario's members, set against that floor,
says whether their difference is the modes' or the chaos's.

``python scripts/realtime_optimality.py`` runs it and writes the figures (docs/realtime.md).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import stats

from ..controllers.mpc.controller import LexMPC
from ..controllers.mpc.horizon import Grid
from ..controllers.rates import StepRates
from ..problem.discovery import load_problem
from ..problem.problem import Problem
from ..simulation import Log
from ..tasks.taskspace import TaskSpace

#: the input-rate weights compared: the paper's formulation and the case study's recommended one
RATE_WEIGHTS = (0.0, 0.01)
#: the size of the moves of a scenario's initial configuration that make its other members (rad or m)
PERTURBATION = 1e-9
#: the spread of the scenarios' initial configurations around the default q0 (the cart-arm's cart [m]
#: and joints [rad]; 0.3 for every coordinate of another robot)
Q0_SPREAD = np.array([0.25, 0.3, 0.3])


def scenario_q0(problem_q0: np.ndarray, index: int, seed: int = 0) -> np.ndarray:
    """The initial configuration of scenario ``index``: the default for 0, else drawn uniformly within
    +-:data:`Q0_SPREAD` of it (reproducibly from ``seed`` and ``index``).
    """
    q0 = np.asarray(problem_q0, float)
    if index == 0:
        return q0
    spread = Q0_SPREAD if q0.size == Q0_SPREAD.size else np.full(q0.size, 0.3)   # another robot: 0.3 each
    rng = np.random.default_rng([seed, index])
    return q0 + rng.uniform(-1.0, 1.0, q0.size) * spread


def member_q0(q0: np.ndarray, member: int, seed: int = 0, index: int = 0) -> np.ndarray:
    """Member ``member`` of a scenario's ensemble: ``q0`` itself for 0, else ``q0`` moved by a normal
    draw of standard deviation :data:`PERTURBATION` (reproducibly from ``seed``, ``index`` and ``member``).
    """
    q0 = np.asarray(q0, float)
    if member == 0:
        return q0
    return q0 + np.random.default_rng([seed, index, member, 1]).standard_normal(q0.size) * PERTURBATION


def _closed_loop(problem: Problem, mode: str, options: dict) -> tuple[Log, list[np.ndarray | None], LexMPC]:
    """A closed loop of ``mode``, with level 1's plan U after every step (None where level 1 was not solved)."""
    mpc = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode=mode, **options)
    plans: list[np.ndarray | None] = []
    step = mpc.step

    def recorded(t: float, x: np.ndarray, refs: Any) -> Any:
        res = step(t, x, refs)
        last = mpc.levels[0].last_solution
        plans.append(None if last is None else last[0])
        return res

    mpc.step = recorded                                   # type: ignore[method-assign,assignment]
    return problem.simulate(mpc, progress=False), plans, mpc


def cost_per_step(problem: Problem, log: Log) -> np.ndarray:
    """J (62) of each control interval of ``log`` (rectangle rule): dt (phi |u|^2 + sum_i lambda_i |eta_i|^2)."""
    w = {t.name: t.cost_weight for t in problem.hierarchy.tasks}
    return log.dt * (problem.params["phi"] * np.sum(log.u**2, axis=1)
                     + sum(w[n] * np.sum(e**2, axis=1) for n, e in log.eta.items()))


def _J(problem: Problem, log: Log) -> tuple[float, float]:
    """(J over the run, J over its first second), (62) by the rectangle rule as :meth:`Log.metrics`."""
    inst = cost_per_step(problem, log)
    return float(np.sum(inst)), float(np.sum(inst[:int(round(1.0 / log.dt))]))


def _parts(problem: Problem, log: Log) -> dict:
    """J's input part h phi sum |u|^2, its tracking part (the rest), and the inputs' total variation
    sum |u_{k+1} - u_k|.
    """
    effort = float(problem.params["phi"] * log.dt * np.sum(log.u**2))
    return {"effort": effort, "tracking": _J(problem, log)[0] - effort,
            "total_variation": float(np.sum(np.abs(np.diff(log.u, axis=0))))}


def level1_costs(mpc: LexMPC, t: float, x: np.ndarray, refs: Any, plans: list[np.ndarray],
                 u_prev: np.ndarray | None = None, t_prev: float | None = None) -> list[float]:
    """J_1(U) (module docstring) of each input sequence U of ``plans`` on one level-1 NLP of ``mpc``
    at (t, x), the rate terms from the input ``u_prev`` applied from ``t_prev`` (as the MPC's own step
    at t saw them).
    """
    rates = None
    if mpc.rates is not None:
        dt = 0.0 if u_prev is None or t_prev is None else t - t_prev
        rates = StepRates(mpc.rates, None if dt <= 0.0 else u_prev, dt, mpc.h, mpc.u_min, mpc.u_max)
    grid = Grid.build(t, mpc.h, mpc.N, refs, mpc.hierarchy.names)
    nominal = mpc.nominal_plan(x, grid, refs, rates)
    level = mpc.levels[0]
    ts = TaskSpace(mpc.system, mpc.hierarchy, t, x, refs.at(t))
    rows = level.rows(ts, nominal.U[0])
    nlp = level.nlp(grid, x, nominal, rates)
    return [float(nlp.stage_cost(nlp.rollout(U), U)) + level.slack_cost(rows, U[0]) for U in plans]


def same_states(problem: Problem, log: Log, plans: list[np.ndarray | None], mode: str, options: dict,
                judge: LexMPC) -> dict:
    """Level 1's cost gap of ``mode`` against the converged plans ``plans`` on the states of ``log``."""
    refs = problem.references()
    mpc = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode=mode, **options)
    J_mode, J_conv = [], []
    for k in range(len(log.t)):
        if k and mpc.rates is not None:
            mpc.set_previous_input(log.t[k - 1], log.u[k - 1])
        mpc.step(log.t[k], log.x[k], refs)
        last, conv = mpc.levels[0].last_solution, plans[k]
        if last is None or conv is None:
            continue
        u_prev, t_prev = (log.u[k - 1], log.t[k - 1]) if k else (None, None)
        costs = level1_costs(judge, log.t[k], log.x[k], refs, [last[0], conv], u_prev, t_prev)
        J_mode.append(costs[0])
        J_conv.append(costs[1])
    a, b = np.asarray(J_mode), np.asarray(J_conv)
    # per-step relative gaps where the converged cost is not negligible (near a set-point it tends to 0)
    keep = b > 1e-3 * np.median(b) if b.size else np.zeros(0, bool)
    gap = a[keep] / b[keep] - 1.0
    return {"states": int(a.size), "states_compared": int(gap.size),
            "total_gap": float(a.sum() / b.sum() - 1.0) if b.size else float("nan"),
            "gap_median": float(np.median(gap)) if gap.size else float("nan"),
            "gap_p95": float(np.percentile(gap, 95)) if gap.size else float("nan"),
            "gap_max": float(np.max(gap)) if gap.size else float("nan"),
            "gap_min": float(np.min(gap)) if gap.size else float("nan"),
            "within_1pct": float(np.mean(gap <= 0.01)) if gap.size else float("nan")}


def ratio_statistics(values: list[float]) -> dict:
    """Mean, sample std, min and max of per-scenario ratios, and with two or more the 95% confidence
    interval of their mean, mean -+ t_{0.975, n-1} std / sqrt(n) ("ci95"; absent for one value).
    """
    r = np.asarray(values, float)
    out: dict[str, Any] = {"mean": float(r.mean()), "std": float(r.std(ddof=1)) if r.size > 1 else 0.0,
                           "min": float(r.min()), "max": float(r.max())}
    if r.size > 1:
        half = float(stats.t.ppf(0.975, r.size - 1)) * out["std"] / np.sqrt(r.size)
        out["ci95"] = [out["mean"] - half, out["mean"] + half]
    return out


def run(mode: str = "realtime", scenarios: int = 8, duration: float = 10.0, rate_weight: float = 0.0,
        seed: int = 0, problem_name: str = "cart-arm", echo: Callable[[str], None] = print,
        members: int = 1, mode_options: dict | None = None, same_states_measure: bool = True) -> dict:
    """``mode`` against ``converged`` over ``scenarios`` closed loops of ``duration`` s (module docstring),
    each scenario run from ``members`` initial configurations (:func:`member_q0`); ``mode_options`` are
    given to ``mode``'s MPC alone (e.g. ``{"compiled_sqp": True}``: the converged mode's compiled loop
    against its Python loop). ``same_states_measure=False`` leaves out the level-1 gaps at the same
    states (the longest part of a scenario after the closed loops), for studies of many scenarios.

    Returns:
        {"closed_loops": one entry per scenario (q0, J and J at 1 s of both modes, their ratios, J's
        input and tracking parts and the inputs' total variation of each: all of the scenario's own q0;
        with ``members`` > 1 also "members": both modes' J from every member, the ratio of their means
        and each mode's relative spread over the members), "J_ratio": mean, std, min, max over the
        scenarios with the 95% interval of the mean (:func:`ratio_statistics`; and "J_ratio_1s"),
        "J_ratio_pooled": sum J_mode / sum J_converged over the scenarios, "total_variation_ratio": the
        mode's over converged's, "same_states": the level-1 gaps of every scenario and their totals
        (None without the measure); with ``members`` > 1 also
        "J_ratio_of_means" (mean, std, min, max over the scenarios) and "member_spread" (each mode's
        relative spread over a scenario's members, mean and max over the scenarios)}.
    """
    if scenarios < 1:
        raise ValueError(f"scenarios: give at least one closed loop, not {scenarios}")
    if members < 1:
        raise ValueError(f"members: give at least one closed loop per scenario, not {members}")
    options = {"rate_weight": rate_weight}
    fast = {**options, **(mode_options or {})}
    loops, gaps = [], []
    for i in range(scenarios):
        base = load_problem(problem_name, {"duration": duration})
        q0 = scenario_q0(np.asarray(base.params["q0"], float), i, seed)
        overrides = {"duration": duration, "q0": q0.tolist()}
        problem = load_problem(problem_name, overrides)
        log_c, plans, judge = _closed_loop(problem, "converged", options)
        log_m, _, _ = _closed_loop(load_problem(problem_name, overrides), mode, fast)
        (Jc, Jc1), (Jm, Jm1) = _J(problem, log_c), _J(problem, log_m)
        same = same_states(problem, log_c, plans, mode, fast, judge) if same_states_measure else None
        entry = {"scenario": i, "q0": q0.tolist(), "J_converged": Jc, "J_mode": Jm, "J_ratio": Jm / Jc,
                 "J_1s_converged": Jc1, "J_1s_mode": Jm1, "J_ratio_1s": Jm1 / Jc1,
                 "parts_converged": _parts(problem, log_c), "parts_mode": _parts(problem, log_m),
                 "diverged": bool(log_c.diverged or log_m.diverged), "same_states": same}
        if members > 1:
            entry["members"] = _members(problem_name, duration, q0, members, seed, i, mode, options, fast,
                                        Jc, Jm)
        loops.append(entry)
        if same is not None:
            gaps.append(same)
        pc, pm = entry["parts_converged"], entry["parts_mode"]
        ens = entry.get("members")
        echo(f"scenario {i}: J {mode} / converged = {Jm:.1f} / {Jc:.1f} = {Jm / Jc:.4f} (first second "
             f"{Jm1 / Jc1:.4f}; input part {pm['effort']:.1f} / {pc['effort']:.1f}, tracking part "
             f"{pm['tracking']:.1f} / {pc['tracking']:.1f}, total variation of u {pm['total_variation']:.0f} / "
             f"{pc['total_variation']:.0f})"
             + ("" if same is None else
                f"; level 1 at the same states: total gap {same['total_gap']:+.2%}, median "
                f"{same['gap_median']:+.2%}, p95 {same['gap_p95']:+.2%}, within 1% at {same['within_1pct']:.0%}")
             + ("" if ens is None else
                f"; over {members} members moved by {PERTURBATION:g}: ratio of mean J {ens['J_ratio_of_means']:.4f}, "
                f"J's spread converged {ens['spread_converged']:.2%}, {mode} {ens['spread_mode']:.2%}"))

    totals = np.asarray([g["total_gap"] for g in gaps])
    tv = np.asarray([e["parts_mode"]["total_variation"] / e["parts_converged"]["total_variation"] for e in loops])
    out = {"mode": mode, "mode_options": dict(mode_options or {}), "problem": problem_name, "duration_s": duration,
           "rate_weight": rate_weight, "seed": seed, "members": members, "closed_loops": loops,
           "J_ratio": ratio_statistics([e["J_ratio"] for e in loops]),
           "J_ratio_1s": ratio_statistics([e["J_ratio_1s"] for e in loops]),
           "J_ratio_pooled": float(sum(e["J_mode"] for e in loops) / sum(e["J_converged"] for e in loops)),
           "total_variation_ratio": {"mean": float(tv.mean()), "min": float(tv.min()), "max": float(tv.max())},
           "same_states": None if not gaps else
           {"total_gap_mean": float(totals.mean()), "total_gap_max": float(totals.max()),
            "gap_median_of_medians": float(np.median([g["gap_median"] for g in gaps])),
            "gap_p95_max": float(np.max([g["gap_p95"] for g in gaps]))}}
    if members > 1:
        ens = [e["members"] for e in loops]
        out["perturbation"] = PERTURBATION
        out["J_ratio_of_means"] = ratio_statistics([m["J_ratio_of_means"] for m in ens])
        out["member_spread"] = {k: {"mean": float(np.mean([m[f"spread_{k}"] for m in ens])),
                                    "max": float(np.max([m[f"spread_{k}"] for m in ens]))}
                                for k in ("converged", "mode")}
    return out


def _members(problem_name: str, duration: float, q0: np.ndarray, members: int, seed: int, index: int,
             mode: str, options: dict, mode_options: dict, Jc: float, Jm: float) -> dict:
    """Both modes' J from each member of one scenario (converged's MPC built with ``options``, ``mode``'s
    with ``mode_options``; member 0's are ``Jc`` and ``Jm``, already run):
    the lists, the ratio of their means, and each mode's relative spread (sample std / mean).
    """
    J_conv, J_mode = [Jc], [Jm]
    for m in range(1, members):
        overrides = {"duration": duration, "q0": member_q0(q0, m, seed, index).tolist()}
        problem = load_problem(problem_name, overrides)
        J_conv.append(_J(problem, _closed_loop(problem, "converged", options)[0])[0])
        J_mode.append(_J(problem, _closed_loop(load_problem(problem_name, overrides), mode, mode_options)[0])[0])
    conv, fast = np.asarray(J_conv), np.asarray(J_mode)
    return {"J_converged": J_conv, "J_mode": J_mode, "J_ratio_of_means": float(fast.mean() / conv.mean()),
            "spread_converged": float(conv.std(ddof=1) / conv.mean()),
            "spread_mode": float(fast.std(ddof=1) / fast.mean())}


def summary_line(r: dict) -> str:
    """One line of :func:`run`'s figures."""
    jr, j1, same = r["J_ratio"], r["J_ratio_1s"], r["same_states"]
    n = len(r["closed_loops"])
    tv = r["total_variation_ratio"]
    ci = jr.get("ci95")
    return (f"{r['mode']} against converged, rate_weight {r['rate_weight']:g}: J ratio over {n} closed loops of "
            f"{r['duration_s']:g} s mean {jr['mean']:.4f}"
            + ("" if ci is None else f" (95% interval of the mean {ci[0]:.4f} .. {ci[1]:.4f})")
            + f", pooled {r['J_ratio_pooled']:.4f}"
            + f", std {jr['std']:.4f}, range {jr['min']:.4f} .. "
            f"{jr['max']:.4f}; first second mean {j1['mean']:.4f}, range {j1['min']:.4f} .. {j1['max']:.4f}; "
            f"total variation of u ratio mean {tv['mean']:.3f} ({tv['min']:.3f} .. {tv['max']:.3f})"
            + ("" if not same else
               f"; level 1 at the same states: total gap mean {same['total_gap_mean']:+.2%}, max "
               f"{same['total_gap_max']:+.2%}, per-step median {same['gap_median_of_medians']:+.3%}, largest p95 "
               f"{same['gap_p95_max']:+.2%}")
            + ("" if r.get("members", 1) <= 1 else
               f"; over {r['members']} members a scenario: ratio of mean J mean {r['J_ratio_of_means']['mean']:.4f}, "
               f"range {r['J_ratio_of_means']['min']:.4f} .. {r['J_ratio_of_means']['max']:.4f}; J's spread over "
               f"members (mean over scenarios) converged {r['member_spread']['converged']['mean']:.2%}, "
               f"{r['mode']} {r['member_spread']['mode']['mean']:.2%}"))
