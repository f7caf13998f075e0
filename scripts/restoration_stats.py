"""How often an MPC mode's level result breaks a terminal bound and is moved back towards its warm
start (``level_nlp.restore_feasibility``; docs/realtime.md), per level over a closed loop, and the
mode's J against the converged mode's on the same problem.

    python scripts/restoration_stats.py [--problem panda] [--duration 3] [--modes realtime,default]

For each level: the share of steps whose result was kept as the SQP left it, restored (with the
distribution of the fraction of the step kept, alpha), or replaced by the warm start (alpha = 0).
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from lexmpc import load_problem
from lexmpc.experiments.bench import closed_loop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="panda")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--modes", default="realtime,default")
    args = ap.parse_args()
    J = {}
    for mode in [*args.modes.split(","), "converged"]:
        problem = load_problem(args.problem, {"duration": args.duration})
        res, log, mpc = closed_loop(problem, mode, rate_weight=problem.params.get("rate_weight", 0.0))
        J[mode] = res["J"]
        for p in range(1, len(mpc.levels) + 1):
            alphas = [lv.restored_alpha for r in log.results for lv in r.levels if lv.level == p]
            restored = [a for a in alphas if a is not None]
            counts = Counter(restored)
            kept = len(alphas) - len(restored)
            print(f"{args.problem}, {mode}, level {p}: {len(alphas)} solves; kept as solved {kept}, "
                  f"restored {len(restored)} (median alpha {np.median(restored) if restored else float('nan'):.2f}; "
                  + ", ".join(f"{a:g}: {counts[a]}" for a in sorted(counts, reverse=True)) + ")")
    for mode, value in J.items():
        change = 100 * (value / J["converged"] - 1)
        print(f"{args.problem}, {mode}: J over {args.duration:g} s {value:.3f} ({change:+.2f}% against converged)")


if __name__ == "__main__":
    main()
