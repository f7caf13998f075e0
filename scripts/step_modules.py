"""Which lexmpc modules one control step of the MPC goes through (default mode, case study).

    python scripts/step_modules.py                   # this checkout
    python scripts/step_modules.py --set rate_weight=0   # the paper's formulation
    git worktree add /tmp/lexmpc-old eadbe4e && PYTHONPATH=/tmp/lexmpc-old python scripts/step_modules.py --old

One warm-up step, then a profiled step: the lexmpc modules whose functions it calls, the modules that
call into other lexmpc modules (where the control flow lives), and the pairs of modules that call
each other (a callback counts: the SQP calls the level's slack cost). ``--old`` drives the API of
the flat package before commit a4aecc8.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", action="store_true", help="the flat package's API (before the layers)")
    ap.add_argument("--set", action="append", default=[], help="a cart-arm parameter, KEY=VALUE")
    args = ap.parse_args(argv)
    from lexmpc import load_problem
    problem = load_problem("cart-arm", args.set) if args.set else load_problem("cart-arm")
    if args.old:
        from lexmpc import make_controller
        mpc = make_controller("mpc", problem)
        _, refs = problem.scenario.validated(problem.system, problem.hierarchy)
    else:
        mpc = problem.controller("mpc")
        refs = problem.references()
    x = np.concatenate([problem.scenario.q0, problem.scenario.dq0])
    mpc.step(0.0, x, refs)
    called, edges = set(), set()
    ours = ("lexmpc", "problems")

    def profile(frame, event, arg):
        if event != "call":
            return
        mod = frame.f_globals.get("__name__", "")
        if not mod.startswith(ours):
            return
        called.add(mod)
        caller = frame.f_back.f_globals.get("__name__", "") if frame.f_back else ""
        if caller.startswith(ours) and caller != mod:
            edges.add((caller, mod))

    sys.setprofile(profile)
    mpc.step(0.02, x, refs)
    sys.setprofile(None)
    callers = sorted({a for a, _ in edges})
    both_ways = sorted({tuple(sorted(e)) for e in edges if (e[1], e[0]) in edges})
    print(f"modules called in one step: {len(called)}")
    for m in sorted(called):
        print(f"  {m}")
    print(f"modules that call into other lexmpc modules: {len(callers)}: {', '.join(callers)}")
    print(f"pairs of modules calling each other: {len(both_ways)}: " + "; ".join(" <-> ".join(p) for p in both_ways))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
