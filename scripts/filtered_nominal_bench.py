"""The filtered nominal rollout with joint limits: one compiled call up to the first filtered stage
against the stage-by-stage loop, on the same closed loop.

    python scripts/filtered_nominal_bench.py [--problem panda] [--duration 5]

Runs the problem's realtime closed loop with its joint limits twice, with the compiled filtered rollout
(``CompiledHorizon.has_filtered_nominal``) and without it (the filter and one compiled interval per
stage), times every call of ``LexMPC.nominal_plan`` and prints the median per step of each, the median
step, and the largest difference between the two loops' inputs (0 when they are the same bit for bit).
"""

import argparse
import time

import numpy as np

import lexmpc as lm
from lexmpc.experiments.bench import closed_loop


def run(problem, compiled_filter: bool) -> tuple[list[float], dict, np.ndarray]:
    times: list[float] = []

    def configure(mpc) -> None:
        if mpc.compiled is None or not mpc.compiled.has_filtered_nominal:
            raise SystemExit("this problem's MPC has no compiled filtered nominal rollout "
                             "(no joint limits, or its law is not compiled)")
        mpc.compiled.has_filtered_nominal = compiled_filter
        plan = mpc.nominal_plan

        def timed(*args, **kwargs):
            start = time.perf_counter()
            out = plan(*args, **kwargs)
            times.append(time.perf_counter() - start)
            return out
        mpc.nominal_plan = timed

    res, log, _ = closed_loop(problem, "realtime", configure, rate_weight=problem.params.get("rate_weight", 0.0),
                              barriers=problem.barriers)
    return times, res, np.asarray(log.u)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="panda")
    ap.add_argument("--duration", type=float, default=5.0)
    args = ap.parse_args()
    problem = lm.load_problem(args.problem, {"duration": args.duration})
    if problem.barriers is None:
        ap.error(f"--problem: the {args.problem} scenario has no joint limits")
    inputs = []
    for compiled_filter, name in ((True, "one call up to the first filtered stage"), (False, "stage by stage")):
        times, res, u = run(problem, compiled_filter)
        inputs.append(u)
        print(f"{name}: nominal rollout {1e3 * np.median(times):.2f} ms median over {len(times)} steps; "
              f"step {res['timing']['median_ms']:.1f} ms median, fallbacks {res['fallbacks']}")
    print(f"largest input difference between the two loops: {np.max(np.abs(inputs[0] - inputs[1])):.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
