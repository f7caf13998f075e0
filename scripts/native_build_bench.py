"""The compiled model numerics built portable (-O2, the default) against built for this processor
(``LEXMPC_NATIVE=1``: -O3 -march=native), timed function by function in one process.

    python scripts/native_build_bench.py [--problem panda] [--repeat 300]

Both builds of the MPC's compiled horizon are loaded side by side; each takes one realtime step from
the scenario's start (so every function's inputs are those of a real call), the portable build's
inputs are copied into the native build's, and then every function of the two is called in turn,
``--repeat`` times, alternating, so that a change of the machine's speed during the run falls on both
alike. Prints the median time of each function in each build, their ratio, and the largest
difference of their results (relative to the largest result).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import lexmpc as lm


def build(problem_name: str, native: bool):
    """The realtime MPC of the problem, built with or without native code, after one step."""
    os.environ["LEXMPC_NATIVE"] = "1" if native else "0"
    problem = lm.load_problem(problem_name)
    mpc = problem.controller("mpc", mode="realtime")
    if mpc.compiled is None or mpc.compiled.backend != "c":
        raise SystemExit(f"{problem_name}: no compiled C numerics here ({mpc.numerics_reason})")
    x0 = np.concatenate([problem.scenario.q0, problem.scenario.dq0])
    mpc.step(0.0, x0, problem.references())
    return mpc.compiled._f


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default="panda")
    ap.add_argument("--repeat", type=int, default=300)
    args = ap.parse_args(argv)
    saved = os.environ.get("LEXMPC_NATIVE")
    try:
        portable, native = build(args.problem, False), build(args.problem, True)
    finally:
        os.environ.pop("LEXMPC_NATIVE", None) if saved is None else os.environ.__setitem__("LEXMPC_NATIVE", saved)
    names = [n for n in portable if n in native]
    for n in names:
        for a, b in zip(portable[n]._in, native[n]._in):
            b[:] = a
    times: dict[tuple[str, str], list[float]] = {(n, k): [] for n in names for k in ("portable", "native")}
    for _ in range(args.repeat):
        for n in names:
            for kind, fns in (("portable", portable), ("native", native)):
                t0 = time.perf_counter()
                fns[n]._eval()
                times[(n, kind)].append(time.perf_counter() - t0)
    print(f"{args.problem}: median per call over {args.repeat} alternating calls")
    print(f"{'function':<16} {'portable [us]':>14} {'native [us]':>12} {'ratio':>7} {'largest difference':>19}")
    for n in names:
        a, b = (1e6 * float(np.median(times[(n, k)])) for k in ("portable", "native"))
        scale = max(float(np.max(np.abs(o))) for o in portable[n]._out) or 1.0
        diff = max(float(np.max(np.abs(x - y))) for x, y in zip(portable[n]._out, native[n]._out)) / scale
        print(f"{n:<16} {a:>14.1f} {b:>12.1f} {b / a:>7.2f} {diff:>19.1e}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
