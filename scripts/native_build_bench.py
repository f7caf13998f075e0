"""Two builds of the compiled model numerics timed function by function in one process: the default
(portable) build against the one for this processor (``LEXMPC_NATIVE=1``: -O3 -march=native), or with
``--against plain`` the plain -O2 build (no AVX2 flags, lexmpc/model/compiled.py) against the default.

    python scripts/native_build_bench.py [--problem panda] [--repeat 300] [--against native|plain]

Both builds of the MPC's compiled horizon are loaded side by side; each takes one realtime step from
the scenario's start (so every function's inputs are those of a real call), the first build's
inputs are copied into the second's, and then every function of the two is called in turn,
``--repeat`` times, alternating, so that a change of the machine's speed during the run falls on both
alike. Prints the median time of each function in each build, their ratio, and the largest
difference of their results (relative to the largest result; 0 means equal bit for bit).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import lexmpc as lm


def build(problem_name: str, kind: str):
    """The compiled functions of the problem's realtime MPC built ``kind`` ("plain", "portable" or
    "native"), after one step."""
    from lexmpc.model import compiled
    os.environ["LEXMPC_NATIVE"] = "1" if kind == "native" else "0"
    saved = compiled.has_avx2
    if kind == "plain":
        compiled.has_avx2 = lambda: False                # type: ignore[assignment]
    try:
        problem = lm.load_problem(problem_name)
        mpc = problem.controller("mpc", mode="realtime")
    finally:
        compiled.has_avx2 = saved                        # type: ignore[assignment]
    if mpc.compiled is None or mpc.compiled.backend != "c":
        raise SystemExit(f"{problem_name}: no compiled C numerics here ({mpc.numerics_reason})")
    x0 = np.concatenate([problem.scenario.q0, problem.scenario.dq0])
    mpc.step(0.0, x0, problem.references())
    return mpc.compiled._f


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="panda")
    ap.add_argument("--repeat", type=int, default=300)
    ap.add_argument("--against", choices=("native", "plain"), default="native",
                    help="native: the default build against -march=native; plain: -O2 alone against the default")
    args = ap.parse_args(argv)
    kinds = ("portable", "native") if args.against == "native" else ("plain", "portable")
    saved = os.environ.get("LEXMPC_NATIVE")
    try:
        builds = {k: build(args.problem, k) for k in kinds}
    finally:
        os.environ.pop("LEXMPC_NATIVE", None) if saved is None else os.environ.__setitem__("LEXMPC_NATIVE", saved)
    first, second = (builds[k] for k in kinds)
    names = [n for n in first if n in second]
    for n in names:
        for a, b in zip(first[n]._in, second[n]._in):
            b[:] = a
    times: dict[tuple[str, str], list[float]] = {(n, k): [] for n in names for k in kinds}
    for _ in range(args.repeat):
        for n in names:
            for kind in kinds:
                t0 = time.perf_counter()
                builds[kind][n]._eval()
                times[(n, kind)].append(time.perf_counter() - t0)
    print(f"{args.problem}: median per call over {args.repeat} alternating calls")
    heads = [f"{k} [us]" for k in kinds]
    print(f"{'function':<16} {heads[0]:>14} {heads[1]:>14} {'ratio':>7} {'largest difference':>19}")
    for n in names:
        a, b = (1e6 * float(np.median(times[(n, k)])) for k in kinds)
        scale = max(float(np.max(np.abs(o))) for o in first[n]._out) or 1.0
        diff = max(float(np.max(np.abs(x - y))) for x, y in zip(first[n]._out, second[n]._out)) / scale
        print(f"{n:<16} {a:>14.1f} {b:>14.1f} {b / a:>7.2f} {diff:>19.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
