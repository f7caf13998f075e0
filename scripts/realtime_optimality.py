"""How far the realtime (or rti) mode is from the converged one (docs/realtime.md): J over many closed
loops of the case study from different initial configurations, and level 1's cost at the same states
(lexmpc/experiments/optimality.py).

    python scripts/realtime_optimality.py [--mode realtime] [--scenarios 8] [--duration 10]
        [--rate-weights 0,0.01] [--members 1] [--compiled-sqp] [--sqp-iterations K] [--sqp-rescue R] [--no-same-states]
        [--out runs/optimality.json]

Each formulation's summary line gives the J ratio's mean over the scenarios with its 95% confidence
interval: with many scenarios (``--scenarios 64 --no-same-states``, about 10 minutes a formulation)
it says to what width the mean is within 1% of converged.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lexmpc.experiments.optimality import run, summary_line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", default="realtime")
    ap.add_argument("--scenarios", type=int, default=8)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--rate-weights", default="0,0.01", help="comma-separated; 0: the paper's formulation")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--members", type=int, default=1,
                    help="closed loops per scenario: its own initial state and copies moved by 1e-9 (the chaos)")
    ap.add_argument("--compiled-sqp", action="store_true",
                    help="run the compared mode on its compiled level SQP (e.g. --mode converged: the converged "
                         "mode's compiled loop against its Python loop)")
    ap.add_argument("--sqp-iterations", type=int, default=None,
                    help="the compared mode's SQP iterations per level (its mode's count by default)")
    ap.add_argument("--sqp-rescue", type=int, default=None,
                    help="the compared mode's rescue: SQP iterations a level goes on for where its result would "
                         "be replaced by its warm start (LexMPC(sqp_rescue=...))")
    ap.add_argument("--no-same-states", dest="same_states", action="store_false",
                    help="leave out the level-1 gaps at the same states (the closed loops' J only; faster)")
    ap.add_argument("--out", type=Path, default=Path("runs/optimality.json"))
    args = ap.parse_args()
    results = []
    options: dict = {"compiled_sqp": True} if args.compiled_sqp else {}
    if args.sqp_iterations is not None:
        options["sqp_iterations"] = args.sqp_iterations
    if args.sqp_rescue is not None:
        options["sqp_rescue"] = args.sqp_rescue
    for w in (float(s) for s in args.rate_weights.split(",") if s.strip()):
        print(f"rate_weight {w:g}:")
        r = run(args.mode, args.scenarios, args.duration, w, args.seed, members=args.members,
                mode_options=options or None,
                same_states_measure=args.same_states)
        print(summary_line(r))
        results.append(r)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
