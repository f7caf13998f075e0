"""What more SQP iterations a level cost the realtime mode (docs/realtime.md, "Over 64 scenarios"): its
step time and J with ``sqp_iterations`` K, and with its two iterations and the rescue
(``sqp_rescue`` R), on the case study's default scenario (10 s, the paper's formulation and the
recommended rate term) and on the Panda with the URDF's joint limits (5 s), each setting run in turn,
twice, so that a slow period of the machine slows them all.

    python scripts/sqp_iterations_cost.py [--counts 2,4,6] [--rescue 8] [--panda-counts 2,6] [--repeats 2]
"""

from __future__ import annotations

import argparse

from lexmpc.experiments.bench import closed_loop, speed_probe
from lexmpc.problem.discovery import load_problem


def line(what: str, res: dict) -> str:
    t = res["timing"]
    return (f"{what}: median {t['median_ms']:.2f} p95 {t['p95_ms']:.2f} p99 {t['p99_ms']:.2f} ms; J {res['J']:.3f}; "
            f"fallbacks {res['fallbacks']}")


def name(kw: dict, mpc) -> str:
    """K and, with a rescue, R and how many level solves it rescued."""
    rescue = kw.get("sqp_rescue")
    return f"K = {kw['sqp_iterations']}" + ("" if not rescue else f", R = {rescue} ({mpc.info()['rescues']} rescued)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="2,4,6", help="SQP iterations a level on the case study")
    ap.add_argument("--rescue", type=int, default=8, help="the rescue's iterations with K = 2 (0: not run)")
    ap.add_argument("--panda-counts", default="2,6", help="SQP iterations a level on the Panda (empty: none)")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    settings = [{"sqp_iterations": int(k)} for k in args.counts.split(",") if k.strip()]
    panda = [{"sqp_iterations": int(k)} for k in args.panda_counts.split(",") if k.strip()]
    if args.rescue:
        settings.append({"sqp_iterations": 2, "sqp_rescue": args.rescue})
        panda.append({"sqp_iterations": 2, "sqp_rescue": args.rescue})
    print(f"speed probe {speed_probe():.4f} s")
    for rep in range(args.repeats):
        for rw in (0.0, 0.01):
            for kw in settings:
                p = load_problem("cart-arm", {"duration": 10.0})
                res, _, mpc = closed_loop(p, "realtime", rate_weight=rw, **kw)
                print(line(f"pass {rep + 1}, cart-arm, rate_weight {rw:g}, {name(kw, mpc)}", res), flush=True)
        for kw in panda:
            p = load_problem("panda", {"duration": 5.0})
            res, _, mpc = closed_loop(p, "realtime", rate_weight=p.params.get("rate_weight", 0.0),
                                      barriers=p.barriers, **kw)
            print(line(f"pass {rep + 1}, panda with joint limits, {name(kw, mpc)}", res), flush=True)
    print(f"speed probe {speed_probe():.4f} s")


if __name__ == "__main__":
    main()
