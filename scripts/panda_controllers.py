"""The Panda scenario (problems/panda.py) with every controller: per-step compute time, fallbacks, errors.

    python scripts/panda_controllers.py [--duration 5] [--out docs/examples/panda] [--runs runs/panda]
                                        [--controllers pd,nominal,pointwise,mpc-realtime,mpc-default]

Each controller runs the default scenario (hand position > hand orientation > posture) for
``--duration`` seconds; the MPC runs with its modes' default QP (the condensed level QP with DAQP)
in its realtime and default modes. It writes each run under
RUNS/NAME/, the task and input figures and ``panda.json`` under OUT/, and prints one line per
controller: the per-step compute time (median, p95, max), the fallbacks in all and at level 1, the
final errors |y - y_d| of the three tasks, and on how many steps V of level 1 (the hand position) rose.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from lexmpc.plotting import save_all
from lexmpc.runs import load_run, run_and_write

RUNS = {"pd": ("pd", {}), "nominal": ("nominal", {}), "pointwise": ("pointwise", {}),
        "mpc-realtime": ("mpc", {"mode": "realtime"}), "mpc-default": ("mpc", {"mode": "default"})}


def level1_fallbacks(run_dir: Path) -> int:
    """Steps whose fallback names level 1 (trajectory.csv's fallback column)."""
    import csv
    with open(run_dir / "trajectory.csv") as fh:
        return sum(1 for row in csv.DictReader(fh) if row["fallback"].startswith("level 1"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--out", type=Path, default=Path("docs/examples/panda"))
    ap.add_argument("--runs", type=Path, default=Path("runs/panda"))
    ap.add_argument("--controllers", default=",".join(RUNS))
    args = ap.parse_args(argv)
    names = [c for c in args.controllers.split(",") if c]
    unknown = [c for c in names if c not in RUNS]
    if unknown:
        ap.error(f"--controllers: unknown {unknown}; valid: {', '.join(RUNS)}")
    results, dirs = {}, []
    for name in names:
        controller, options = RUNS[name]
        out = args.runs / name
        t0 = time.perf_counter()
        summary = run_and_write("panda", controller, [], out, duration=args.duration, quiet=True, options=options)
        wall = time.perf_counter() - t0
        run = load_run(out)
        steps = run.step_time * 1e3
        final = {k: float(np.linalg.norm(run.y[k][-1] - run.yd[k][-1])) for k in run.y}
        results[name] = {"median_ms": float(np.median(steps)), "p95_ms": float(np.percentile(steps, 95)),
                         "max_ms": float(np.max(steps)), "fallbacks": summary["fallbacks"],
                         "level1_fallbacks": level1_fallbacks(out), "failures": summary["failures"],
                         "final_error": final, "run_s": wall, "options": options,
                         "V1_rises": int(np.sum(np.diff(run.V["position"]) > 0)), "steps": len(run.t)}
        r = results[name]
        print(f"{name:13s} step median {r['median_ms']:8.2f} ms  p95 {r['p95_ms']:8.2f}  max {r['max_ms']:8.2f}  "
              f"fallbacks {r['fallbacks']} (level 1: {r['level1_fallbacks']})  V1 rose on {r['V1_rises']} steps  "
              f"final |e| "
              + ", ".join(f"{k} {v:.3g}" for k, v in final.items()) + f"  ({wall:.1f} s)", flush=True)
        dirs.append(out)
    args.out.mkdir(parents=True, exist_ok=True)
    save_all(dirs, args.out)
    (args.out / "panda.json").write_text(json.dumps({"duration_s": args.duration, "results": results}, indent=2) + "\n")
    print(f"figures and panda.json -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
