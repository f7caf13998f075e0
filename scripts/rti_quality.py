"""What the real-time iteration gives up (docs/realtime.md): J of the rti, realtime and converged modes
on the case study over 1 s and 10 s, in the paper's formulation and with the input-rate term, and how
often the rti mode's full step is kept, restored towards the plan above, or replaced by it.

    python scripts/rti_quality.py [--duration 10]
"""

from __future__ import annotations

import argparse

import numpy as np

from lexmpc import load_problem
from lexmpc.experiments.bench import closed_loop


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    args = ap.parse_args()
    for rate_weight in (0.0, 0.01):
        J = {}
        for mode in ("rti", "realtime", "converged"):
            problem = load_problem("cart-arm", {"duration": args.duration})
            res, log, mpc = closed_loop(problem, mode, rate_weight=rate_weight)
            J[mode] = res["J_at_s"]
            if mode == "rti":
                for p in range(1, len(mpc.levels) + 1):
                    alphas = [lv.restored_alpha for r in log.results[1:] for lv in r.levels if lv.level == p]
                    restored = [a for a in alphas if a is not None]
                    print(f"rate_weight {rate_weight}: rti level {p}: full step kept in "
                          f"{100 * np.mean([a is None for a in alphas]):.1f}% of the steps, the plan above in "
                          f"{100 * np.mean([a == 0.0 for a in alphas]):.1f}%, median restored fraction "
                          f"{np.median(restored) if restored else float('nan'):.2f}")
        for mode in ("rti", "realtime"):
            print(f"rate_weight {rate_weight}: {mode} J against converged: "
                  + ", ".join(f"{k} s {100 * (v / J['converged'][k] - 1):+.1f}%" for k, v in J[mode].items()))


if __name__ == "__main__":
    main()
