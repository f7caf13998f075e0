#!/usr/bin/env python
"""Benchmark (not a test): time per call of the nominal task-priority laws on the cart-arm.

States come from a short closed loop of the nominal law (51) on the paper's scenario. On those
states we time, call by call:

    nominal   MinNormLaw.kappa(t, x, refs.at(t))        min-norm RES-CLF commands (47)-(51)
    pd        PDLaw.kappa(t, x, refs.at(t))             PD commands (65) with (39)
    solve     np.linalg.solve(M, rhs)                   reference: one bare forward-dynamics solve,
                                                        M and rhs = u - C dq - G computed beforehand
    dynamics  system.forward_dynamics(q, dq, u)         M, bias and the solve together

``refs.at(t)`` is evaluated before the clock starts, so the laws are timed alone. Every callable
gets a warm-up pass that is not recorded, then ``--repeat`` timed passes over all states with the
garbage collector off. Reported: median, p95, p99 and max in microseconds, and the ratio of each
median (and p95) to the median of the bare solve measured in the same process, i.e. the cost of
one law evaluation in units of one dynamics solve.

    python scripts/bench_nominal.py [--states 500] [--repeat 5] [--warmup 50] [--json PATH]
"""
from __future__ import annotations

import argparse
import gc
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))    # run from a checkout without install

import lexmpc  # noqa: E402
from lexmpc import load_problem  # noqa: E402


def collect_states(problem, n_states: int):
    """(t_k, x_k, u_k) of the first ``n_states`` control steps of a nominal-law closed loop."""
    law = problem.controller("nominal")
    log = problem.simulate(law, duration=n_states * problem.scenario.dt, progress=False)
    if log.diverged or log.fallbacks:
        raise SystemExit("the closed loop used to collect states diverged or fell back; nothing to time")
    return log.t, log.x, log.u


def time_calls(fn, args_list, warmup: int, repeat: int) -> np.ndarray:
    """Seconds per call of ``fn(*args)`` over ``repeat`` passes of ``args_list`` (after a warm-up)."""
    for args in args_list[:warmup]:
        fn(*args)
    clock = time.perf_counter_ns
    out = np.empty(repeat * len(args_list))
    i = 0
    gc_was_on = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeat):
            for args in args_list:
                t0 = clock()
                fn(*args)
                out[i] = clock() - t0
                i += 1
    finally:
        if gc_was_on:
            gc.enable()
    return out * 1e-9


def stats_us(samples: np.ndarray) -> dict:
    us = samples * 1e6
    return {"median_us": float(np.median(us)), "p95_us": float(np.percentile(us, 95)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()), "calls": int(us.size)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--states", type=int, default=500, help="closed-loop states to time on (default 500)")
    ap.add_argument("--repeat", type=int, default=5, help="timed passes over the states (default 5)")
    ap.add_argument("--warmup", type=int, default=50, help="untimed calls before timing (default 50)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures to PATH as JSON")
    args = ap.parse_args(argv)
    if args.states < 1 or args.repeat < 1 or args.warmup < 0:
        ap.error("--states and --repeat must be >= 1, --warmup >= 0")

    problem = load_problem("cart-arm")
    system = problem.system
    _, refs = problem.scenario.validated(system, problem.hierarchy)
    T, X, U = collect_states(problem, args.states)
    n = system.n
    refs_at = [refs.at(t) for t in T]                     # outside the clock
    M = [system.mass_matrix(x[:n]) for x in X]
    rhs = [u - system.bias(x[:n], x[n:]) for x, u in zip(X, U)]

    nominal = problem.controller("nominal")
    pd = problem.controller("pd")
    cases = {
        "solve": (np.linalg.solve, list(zip(M, rhs))),
        "dynamics": (system.forward_dynamics, [(x[:n], x[n:], u) for x, u in zip(X, U)]),
        "nominal": (nominal.kappa, list(zip(T, X, refs_at))),
        "pd": (pd.kappa, list(zip(T, X, refs_at))),
    }
    # sanity: the law reproduces the inputs the closed loop applied
    err = max(float(np.max(np.abs(nominal.kappa(t, x, r) - u))) for t, x, r, u in zip(T, X, refs_at, U))
    if err > 1e-9:
        raise SystemExit(f"MinNormLaw does not reproduce the logged inputs (max error {err:.3g})")

    results = {name: stats_us(time_calls(fn, a, args.warmup, args.repeat)) for name, (fn, a) in cases.items()}
    ref = results["solve"]["median_us"]
    for r in results.values():
        r["median_ratio"] = r["median_us"] / ref
        r["p95_ratio"] = r["p95_us"] / ref

    print(f"cart-arm, {len(T)} closed-loop states of the nominal law (t = 0 .. {T[-1]:.2f} s), "
          f"{args.repeat} passes, {args.warmup} warm-up calls per callable")
    print(f"{'callable':<10}{'median':>10}{'p95':>10}{'p99':>10}{'max':>10}   {'median/solve':>12}{'p95/solve':>11}")
    print(f"{'':<10}{'[us]':>10}{'[us]':>10}{'[us]':>10}{'[us]':>10}")
    for name, r in results.items():
        print(f"{name:<10}{r['median_us']:10.1f}{r['p95_us']:10.1f}{r['p99_us']:10.1f}{r['max_us']:10.1f}"
              f"   {r['median_ratio']:12.1f}{r['p95_ratio']:11.1f}")
    print("solve = bare np.linalg.solve(M, rhs) on the same states (the unit of the ratios); "
          "dynamics = system.forward_dynamics (M, bias and solve)")

    if args.json:
        doc = {"benchmark": "nominal-law time per call", "problem": "cart-arm", "states": len(T),
               "repeat": args.repeat, "warmup": args.warmup, "reference": "solve", "results": results,
               "versions": {"lexmpc": lexmpc.__version__, "numpy": np.__version__,
                            "python": platform.python_version()},
               "machine": platform.machine(), "processor": platform.processor() or None}
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
