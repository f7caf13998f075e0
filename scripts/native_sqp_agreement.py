"""The compiled SQP (the codegen mode's) against the realtime mode's Python SQP: the same step, input by input.

Two checks, each printing the largest and median |du| and the count above 1e-8:
- random states: the scenario's x(0) with q and dq perturbed (uniform, +-``--spread`` rad and rad/s),
  each stepped cold by both controllers (reset first: no shifted warm start, no multipliers), at t = 0;
- a closed loop driven by the Python SQP, the compiled one stepped on the same states with its own
  warm starts and multipliers (as scripts/compiled_agreement.py does for the model numerics)::

    python scripts/native_sqp_agreement.py [--problem cart-arm] [--states 1000] [--duration 10] [--joint-limits]
                                           [--spread 0.3] [--factorization riccati|dense]

It also prints how the compiled SQP's QPs on the random states were answered (on a working set of
rows, of those how many the Riccati path condensed first, or by DAQP on the whole QP).

With ``--joint-limits`` both controllers keep the scenario's joint limits (the Panda's URDF limits,
as ``lexmpc run panda`` does).
"""

import argparse

import numpy as np
from compiled_agreement import random_state_differences  # the script next to this one

import lexmpc as lm
from lexmpc.experiments.bench import Interleaved


def summary(name: str, d: np.ndarray) -> str:
    return (f"{name}: largest |du| {d.max():.1e}, median {np.median(d):.1e}, above 1e-8: "
            f"{int(np.sum(d > 1e-8))} of {d.size}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="cart-arm")
    ap.add_argument("--states", type=int, default=1000)
    ap.add_argument("--spread", type=float, default=0.3)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--joint-limits", action="store_true", help="the scenario's joint limits in both")
    ap.add_argument("--factorization", default="riccati", choices=("riccati", "dense"),
                    help="the compiled SQP's QP factorization (qp_factorization)")
    args = ap.parse_args()
    problem = lm.load_problem(args.problem, {"duration": args.duration})
    rate = problem.params.get("rate_weight", 0.0)

    barriers = problem.barriers if args.joint_limits else None
    if args.joint_limits and barriers is None:
        ap.error(f"--joint-limits: the {args.problem} scenario has no joint limits")

    def make(mode):
        return lm.LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode=mode,
                         rate_weight=rate, compiled_sqp=None if mode == "codegen" else False, barriers=barriers,
                         qp_factorization=args.factorization)

    python, native = make("realtime"), make("codegen")
    if native.level_sqp != "c":
        print(f"the compiled SQP is unavailable: {native.level_sqp_reason}")
        return 1
    qps = np.zeros(3, int)                   # the compiled SQP's QPs: on a working set, whole, condensed first
    step = native.step

    def counted(*step_args, **step_kwargs):
        result = step(*step_args, **step_kwargs)
        qps[:2] += np.sum([level.native.qp_counts for level in native.levels], axis=0)
        qps[2] += sum(level.native.qp_condensed for level in native.levels)
        return result
    native.step = counted                    # type: ignore[method-assign]
    diffs, fell = random_state_differences(python, native, problem, args.states, args.spread, args.seed)
    print(summary(f"{args.problem}, {diffs.size} random states (cold)", diffs))
    print(f"  left out, a fallback (a level's QP failed) in both: {fell['both']}, in the Python SQP only: "
          f"{fell['first']}, in the compiled SQP only: {fell['second']}")
    print(f"  the compiled SQP's QPs ({args.factorization}): on a working set {qps[0]} (of those, "
          f"condensed first {qps[2]}), whole (DAQP) {qps[1]}")
    both = Interleaved(make("realtime"), make("codegen"))
    problem.simulate(both, progress=False)
    print(summary(f"{args.problem}, the Python SQP's {args.duration:g} s closed loop", np.array(both.differences)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
