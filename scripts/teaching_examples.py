"""Run the teaching examples with every controller and draw their figures (docs/examples.md).

    python scripts/teaching_examples.py [--out docs/examples] [--controllers nominal,pd,pointwise,mpc]

Each example runs its default scenario with each controller (the MPC in its realtime mode), writes the
run directories under runs/examples/NAME/ and the figures under OUT/NAME/, and prints how long it took.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from lexmpc.cli import run_one
from lexmpc.plots import save_all

EXAMPLES = ["point-mass", "planar-arm", "cart-chain"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/examples"))
    ap.add_argument("--controllers", default="nominal,pd,pointwise,mpc")
    ap.add_argument("--runs", type=Path, default=Path("runs/examples"))
    args = ap.parse_args(argv)
    for name in EXAMPLES:
        t0 = time.perf_counter()
        dirs = []
        for ctrl in args.controllers.split(","):
            options = {"mode": "realtime"} if ctrl == "mpc" else {}
            run_one(name, ctrl, [], args.runs / name / ctrl, quiet=True, options=options)
            dirs.append(args.runs / name / ctrl)
        figs = save_all(dirs, args.out / name)
        print(f"{name}: {time.perf_counter() - t0:.1f} s for {len(dirs)} controllers; figures: "
              + ", ".join(str(f) for f in figs))


if __name__ == "__main__":
    main()
