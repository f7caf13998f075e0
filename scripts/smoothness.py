"""How smooth the inputs are: total variation, peaks and J of closed loops, for rate weights and bounds.

    python scripts/smoothness.py                                  # cart-arm, 20 s, the default sweep
    python scripts/smoothness.py --duration 50 --weights 0,0.01 --controllers mpc,pd,nominal
    python scripts/smoothness.py --problem panda --duration 5 --set-rate 'rate_max=[...]'
    python scripts/smoothness.py --out docs/smoothness/cart-arm-20s.json

For every setting: J (62) over the run, the total variation of each input (sum over steps of
|u_k - u_{k-1}|), max |u|, the peak of max_j |u_j| in the first second after each set-point change,
the largest first-step hard-row residual of any level at any step (the CLF rows of level 1 and the
priority rows (16): <= 0 when exact), the largest rate |u_k - u_{k-1}| / dt and, with rate bounds,
its excess over them at the steps that are not a reported conflict (max |u_k - u_{k-1}| - rate_max dt),
the rate conflicts, failures and fallbacks. Runs go to ``--jobs`` processes
(timings are not measured here).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np


def run(job: dict) -> dict:
    """One closed loop and its figures."""
    import lexmpc as lm
    from lexmpc.runs import summarize

    overrides = [f"duration={job['duration']}", *job["set"], *job["extra"]]
    problem = lm.load_problem(job["problem"], overrides)
    options = dict(job["options"])
    controller = problem.controller(job["controller"], **options)
    log = problem.simulate(controller, progress="none")
    summary = summarize(problem, log)
    u, t, dt = log.u, log.t, problem.scenario.dt
    du = np.abs(np.diff(u, axis=0))
    steps = sorted({s for times in problem.references().step_times.values() for s in times})
    peaks = []
    for ts in steps:
        m = (t >= ts - 1e-9) & (t < ts + 1.0)
        if m.any():
            peaks.append(float(np.max(np.abs(u[m]))))
    residual = max((lv.hard_residual for r in log.results for lv in r.levels
                    if lv.u0 is not None and np.isfinite(lv.hard_residual)), default=float("-inf"))
    rate_max = np.asarray(options.get("rate_max", problem.params.values.get("rate_max", np.inf)), float)
    # |u_k - u_{k-1}| - rate_max dt at the steps that are not a reported conflict (<= 0: the bounds hold)
    calm = np.array([r.rate_conflicts == 0 for r in log.results[1:]], bool)
    bounded = np.isfinite(rate_max) & np.ones(u.shape[1], bool)
    rate_excess = (float(np.max((du - np.where(bounded, rate_max, 0.0) * dt)[calm][:, bounded]))
                   if np.any(bounded) and calm.any() else None)
    late = t >= job.get("late", 25.0)
    return {**{k: job[k] for k in ("label", "problem", "controller")}, "options": {k: v for k, v in options.items()},
            "extra": job["extra"], "steps": len(t), "diverged": log.diverged,
            "J": summary["metrics"]["J"], "iae": summary["metrics"]["iae"],
            "tv": du.sum(axis=0).tolist(), "max_abs_u": np.max(np.abs(u), axis=0).tolist(),
            "peaks": peaks, "late_rms_u": float(np.sqrt(np.mean(np.sum(u[late] ** 2, axis=1)))) if late.any() else None,
            "hard_residual": float(residual), "max_rate": (du / dt).max(axis=0).tolist() if len(du) else [],
            "rate_excess": rate_excess, "rate_conflicts": int(sum(r.rate_conflicts for r in log.results)),
            "failures": log.failures, "fallbacks": log.fallbacks,
            "solver_failures": summary["solver_failures"]["total"],
            "step_median_ms": 1e3 * float(np.median([r.solve_time for r in log.results]))}


def table(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    head = ("| setting | J | total variation of u | max abs u | peaks after the steps | late RMS u | "
            "max hard residual | max rate | rate excess | conflicts | failures |")
    out = [head, "| " + " | ".join(["---"] * (head.count("|") - 1)) + " |"]
    for r in rows:
        tv = ", ".join(f"{v:.1f}" for v in r["tv"])
        mu = ", ".join(f"{v:.2f}" for v in r["max_abs_u"])
        pk = ", ".join(f"{v:.1f}" for v in r["peaks"])
        rate = ", ".join(f"{v:.0f}" for v in r["max_rate"])
        late = "" if r["late_rms_u"] is None else f"{r['late_rms_u']:.3f}"
        flag = " (diverged)" if r["diverged"] else ""
        excess = "-" if r["rate_excess"] is None else f"{r['rate_excess']:.1e}"
        out.append(f"| {r['label']}{flag} | {r['J']:.1f} | {tv} | {mu} | {pk} | {late} | {r['hard_residual']:.1e} | "
                   f"{rate} | {excess} | {r['rate_conflicts']} | {r['failures']} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="cart-arm")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--set", action="append", default=[], help="a problem parameter for every run, KEY=VALUE")
    ap.add_argument("--controllers", default="pd,nominal", help="reference controllers run once each")
    ap.add_argument("--weights", default="0,0.001,0.003,0.01,0.03,0.1", help="MPC rate weights")
    ap.add_argument("--mode", default="default", help="the MPC's mode")
    ap.add_argument("--set-rate", action="append", default=[],
                    help="an extra MPC setting run at every weight, e.g. 'rate_max=[200, 200, 200]'")
    ap.add_argument("--pointwise", action="store_true", help="also the pointwise CLF-QP with each reference")
    ap.add_argument("--late", type=float, default=25.0, help="the late window starts here [s] (claim (b))")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = ap.parse_args(argv)
    base = {"problem": args.problem, "duration": args.duration, "set": args.set, "late": args.late}
    jobs = [{**base, "label": name, "controller": name, "options": {}, "extra": []}
            for name in args.controllers.split(",") if name]
    if args.pointwise:
        jobs += [{**base, "label": f"pointwise reference={ref}", "controller": "pointwise", "options": {},
                  "extra": [f"pointwise_reference={ref}"]} for ref in ("zero", "gravity", "nominal")]
    mode = {} if args.mode == "default" else {"mode": args.mode}
    for extra in [[]] + [[s] for s in args.set_rate]:
        for w in [w for w in args.weights.split(",") if w]:
            label = f"mpc{'' if not mode else ' ' + args.mode} rate_weight={w}" + "".join(f" {e}" for e in extra)
            jobs.append({**base, "label": label, "controller": "mpc", "options": mode,
                         "extra": [f"rate_weight={w}", *extra]})
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        rows = []
        for row in pool.map(run, jobs):
            rows.append(row)
            print(f"done: {row['label']} (J {row['J']:.1f})", file=sys.stderr, flush=True)
    print(f"{args.problem}, {args.duration:g} s" + "".join(f", {s}" for s in args.set))
    print(table(rows))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"problem": args.problem, "duration": args.duration, "set": args.set,
                                        "rows": rows}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
