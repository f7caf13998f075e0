"""The compiled level SQP with its QPs factored along the horizon (a Riccati recursion) against the dense
factorization of the condensed Hessian, stepped in turn on the same states (docs/realtime.md):

    python scripts/factorization_compare.py [--problem cart-arm] [--intervals 25] [--duration 2]
                                            [--rate-weight 0.0]

Prints each one's median step and the largest input difference over the Riccati loop's closed loop.
"""
from __future__ import annotations

import argparse

import numpy as np

from lexmpc import load_problem
from lexmpc.controllers.mpc.controller import LexMPC
from lexmpc.experiments.bench import Interleaved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="cart-arm")
    ap.add_argument("--intervals", type=int, default=25)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--rate-weight", type=float, default=0.0)
    args = ap.parse_args()
    problem = load_problem(args.problem, {"duration": args.duration})
    N = args.intervals

    def mpc(factorization: str) -> LexMPC:
        return LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime",
                      horizon=0.02 * N, intervals=N, rate_weight=args.rate_weight, qp_factorization=factorization)

    riccati, dense = mpc("riccati"), mpc("dense")
    if riccati.level_sqp != "c":
        raise SystemExit(f"the compiled SQP is unavailable here: {riccati.level_sqp_reason}")
    both = Interleaved(riccati, dense)
    log = problem.simulate(both, progress=False)
    t_riccati, t_dense = (1e3 * float(np.median(t[1:])) for t in both.times)
    print(f"{args.problem}, N = {N}, rate_weight {args.rate_weight:g}, {args.duration:g} s: Riccati "
          f"{t_riccati:.2f} ms, dense {t_dense:.2f} ms median ({t_dense / t_riccati:.2f}x); largest input difference "
          f"{both.difference:.1e}; fallbacks {log.fallbacks}")


if __name__ == "__main__":
    main()
