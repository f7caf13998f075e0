"""Compiled against numpy model numerics: the MPC stepped on the same states, input by input.

A closed loop is driven by the MPC with numpy numerics; at every step the MPC with compiled numerics
(its own warm starts and multipliers) is given the same time, state and references, and the largest
difference of the two inputs is recorded. Prints the largest and median difference and the steps
above 1e-8; also the time to build the compiled MPC (the first build compiles, later ones load the
cached library). Both run the SQP loop in Python, so the model numerics alone are compared; with
``--compiled-sqp`` the compiled MPC runs its loop compiled too (the realtime mode's default), the whole
compiled path against numpy::

    python scripts/compiled_agreement.py [--problem cart-arm] [--mode realtime] [--duration 10] [--compiled-sqp]
                                         [--states 1000] [--joint-limits]

With ``--states K`` both are also stepped cold on K random states around the scenario's x(0); with
``--joint-limits`` both keep the scenario's joint limits (the Panda's URDF limits). ``--explain I``
steps the I-th of those random states (0-based, the same seed) cold on three loops, numpy numerics,
compiled numerics with the Python SQP and with the compiled SQP, and prints each one's input and, per
level, its status, iterations, restoration and SQP step sizes (where an outlier comes from).
"""

import argparse
import time

import numpy as np

import lexmpc as lm
from lexmpc.experiments.bench import Interleaved


def random_state_differences(first, second, problem, states: int, spread: float = 0.3,
                             seed: int = 0) -> tuple[np.ndarray, dict[str, int]]:
    """Both controllers stepped cold (reset: no shifted warm start, no multipliers) at t = 0 on ``states``
    states around the scenario's x(0) (q and dq perturbed uniformly within +-``spread``): max |du| at each
    state where neither falls back, and how many fell back in both, in the first only, in the second only.
    """
    rng = np.random.default_rng(seed)
    refs, x0 = problem.references(), problem.x0
    diffs, fell = [], {"both": 0, "first": 0, "second": 0}
    for _ in range(states):
        x = x0 + rng.uniform(-spread, spread, x0.size)
        first.reset()
        second.reset()
        a, b = first.step(0.0, x, refs), second.step(0.0, x, refs)
        if a.fallback is not None or b.fallback is not None:      # not a comparison of the two: counted
            fell["both" if a.fallback is not None and b.fallback is not None
                 else "first" if a.fallback is not None else "second"] += 1
            continue
        diffs.append(float(np.max(np.abs(a.u - b.u))))
    return np.array(diffs), fell


def explain(problem, numpy_mpc, index: int, mode: str, rate, barriers, spread: float = 0.3, seed: int = 0) -> int:
    """The ``index``-th random state of :func:`random_state_differences` stepped cold on three loops."""
    rng = np.random.default_rng(seed)
    for _ in range(index + 1):
        x = problem.x0 + rng.uniform(-spread, spread, problem.x0.size)
    loops = {"numpy numerics, Python SQP": numpy_mpc}
    for name, compiled_sqp in (("compiled numerics, Python SQP", False), ("compiled numerics, compiled SQP", True)):
        loops[name] = lm.LexMPC(problem.system, problem.hierarchy, mode=mode, compiled=True, rate_weight=rate,
                                compiled_sqp=compiled_sqp, barriers=barriers)
    print(f"random state {index} (seed {seed}, spread {spread}): x = {np.array2string(x, precision=6)}")
    inputs = []
    for name, mpc in loops.items():
        mpc.reset()
        res = mpc.step(0.0, x, problem.references())
        inputs.append(res.u)
        print(f"{name}: u = {np.array2string(res.u, precision=10)}")
        for lv in res.levels:
            print(f"  level {lv.level}: {lv.status.value}, {lv.iterations} iterations, restored alpha "
                  f"{lv.restored_alpha}, steps {', '.join(f'{s:.10g}' for s in lv.step_norms)}")
    print(f"max |du|: numpy against compiled numerics (Python SQP) {np.max(np.abs(inputs[0] - inputs[1])):.1e}, "
          f"against the compiled SQP {np.max(np.abs(inputs[0] - inputs[2])):.1e}; the two loops on compiled "
          f"numerics {np.max(np.abs(inputs[1] - inputs[2])):.1e}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="cart-arm")
    ap.add_argument("--mode", default="realtime")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--compiled-sqp", action="store_true", help="the compiled MPC's SQP loop compiled too")
    ap.add_argument("--states", type=int, default=0, help="also step both cold on this many random states")
    ap.add_argument("--joint-limits", action="store_true", help="the scenario's joint limits in both")
    ap.add_argument("--explain", type=int, default=None, help="step the I-th random state on three loops")
    args = ap.parse_args()
    problem = lm.load_problem(args.problem, {"duration": args.duration})
    rate = problem.params.get("rate_weight", 0.0)
    barriers = problem.barriers if args.joint_limits else None
    if args.joint_limits and barriers is None:
        ap.error(f"--joint-limits: the {args.problem} scenario has no joint limits")
    numpy_mpc = lm.LexMPC(problem.system, problem.hierarchy, mode=args.mode, compiled=False, rate_weight=rate,
                          barriers=barriers)
    if args.explain is not None:
        return explain(problem, numpy_mpc, args.explain, args.mode, rate, barriers)
    t0 = time.perf_counter()
    compiled_mpc = lm.LexMPC(problem.system, problem.hierarchy, mode=args.mode, compiled=True, rate_weight=rate,
                             compiled_sqp=True if args.compiled_sqp else False, barriers=barriers)
    print(f"compiled MPC built in {time.perf_counter() - t0:.2f} s ({compiled_mpc.numerics} numerics, SQP loop in "
          f"{compiled_mpc.level_sqp})")
    both = Interleaved(numpy_mpc, compiled_mpc)
    problem.simulate(both, progress=False)
    d = np.array(both.differences)
    print(f"{args.problem}, {args.mode}: largest per-step |du| {d.max():.1e}, median {np.median(d):.1e}, "
          f"steps above 1e-8: {int(np.sum(d > 1e-8))} of {d.size}")
    if args.states:
        d, fell = random_state_differences(numpy_mpc, compiled_mpc, problem, args.states)
        print(f"{args.problem}, {d.size} random states (cold): largest |du| {d.max():.1e}, median "
              f"{np.median(d):.1e}, above 1e-8: {int(np.sum(d > 1e-8))} of {d.size}; left out, a fallback in "
              f"both: {fell['both']}, numpy only: {fell['first']}, compiled only: {fell['second']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
