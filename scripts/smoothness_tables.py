"""The tables of docs/mpc.md, sections 7.3, 7.5 and 7.6, printed from the runs scripts/smoothness.py
wrote into docs/smoothness/*.json (so that the page shows what the runs measured).

    python scripts/smoothness_tables.py [docs/smoothness]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

#: table 7.6: (file, the row's name, default w of the problem)
RUNS = [("cart-arm-20s", "cart-arm, 20 s", "0.01"), ("cart-arm-50s", "cart-arm, 50 s", "0.01"),
        ("heavy-20s", "cart-arm, m0 = 5, m1 = m2 = 1.5, 20 s", ""),
        ("setpoints-20s", "cart-arm, other set-points, 20 s", ""),
        ("initial-20s", "cart-arm, other initial state, 20 s", ""),
        ("realtime-20s", "cart-arm, `realtime` mode, 20 s", ""), ("point-mass-8s", "point-mass, 8 s", "0.01"),
        ("planar-arm-6s", "planar-arm, 6 s", "0.01"), ("cart-chain-6s", "cart-chain, 6 s", "0.01"),
        ("planar-circle-8s", "planar-circle, 8 s", "0"), ("panda-5s", "Panda, 5 s", "0.01")]
#: table 7.5: (file, the row's name, the default reference)
POINTWISE = [("cart-arm-50s", "cart-arm, 50 s", "gravity"), ("planar-arm-6s", "planar-arm, 6 s", "gravity"),
             ("cart-chain-6s", "cart-chain, 6 s", "gravity"),
             ("point-mass-8s", "point-mass, 8 s (no gravity)", "gravity"),
             ("planar-circle-8s", "planar-circle, 8 s (g = 0)", "nominal"), ("panda-5s", "Panda, 5 s", "gravity")]


def rows_of(folder: Path, name: str) -> dict:
    return {r["label"]: r for r in json.loads((folder / f"{name}.json").read_text())["rows"]}


def fallbacks(r: dict) -> str:
    n = r["fallbacks"]
    notes = [f"{n} fallback{'s' if n != 1 else ''}"] if n else []
    if r.get("diverged"):
        notes.append(f"diverged after {r['steps']} steps")
    return f" ({', '.join(notes)})" if notes else ""


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/smoothness")
    print("| problem, run | PD: J | MPC, $w = 0$: J, total variation | MPC, $w = 0.01$: J, total variation "
          "| variation cut | default $w$ |")
    print("| --- | --- | --- | --- | --- | --- |")
    residual = {}
    for name, label, default in RUNS:
        rows = rows_of(folder, name)
        prefix = "mpc realtime" if "realtime" in name else "mpc"
        pd, w0, w1 = rows["pd"], rows[f"{prefix} rate_weight=0"], rows[f"{prefix} rate_weight=0.01"]
        tv0, tv1 = sum(w0["tv"]), sum(w1["tv"])
        extra = ""
        if f"{prefix} rate_weight=0.001" in rows:
            r = rows[f"{prefix} rate_weight=0.001"]
            extra = f" ($w = 0.001$: {r['J']:.1f}, {sum(r['tv']):.1f})"
        cut = "-" if w0.get("diverged") or w1.get("diverged") else f"{tv0 / tv1:.2g}x"
        print(f"| {label} | {pd['J']:.1f} | {w0['J']:.1f}, {tv0:.1f}{fallbacks(w0)} | {w1['J']:.1f}, {tv1:.1f}"
              f"{fallbacks(w1)}{extra} | {cut} | {default} |")
        residual[label] = max(r["hard_residual"] for r in rows.values() if r.get("hard_residual") is not None
                              and r["controller"] == "mpc")
    print()
    print("largest first-step hard-row residual of the MPC runs: "
          + ", ".join(f"{k}: {v:.1e}" for k, v in residual.items()))
    print()
    print("| problem, run | $u_{ref} = 0$ | $G(q)$ | nominal input | nominal law | default |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name, label, default in POINTWISE:
        rows = rows_of(folder, name)
        cells = [f"{rows[f'pointwise reference={ref}']['J']:.1f}{fallbacks(rows[f'pointwise reference={ref}'])}"
                 for ref in ("zero", "gravity", "nominal")]
        print(f"| {label} | {' | '.join(cells)} | {rows['nominal']['J']:.1f} | {default} |")
    print()
    rows = rows_of(folder, "rate-max-20s")
    print("| rate bounds [N/s, N m/s] | J | total variation of u | largest $\\lvert u_k - u_{k-1}\\rvert - r\\Delta t$ "
          "off conflicts | conflicts | failed solves |")
    print("| --- | --- | --- | --- | --- | --- |")
    for label, key in (("none", "mpc rate_weight=0.01"), ("20", "mpc rate_weight=0.01 rate_max=[20, 20, 20]"),
                       ("5", "mpc rate_weight=0.01 rate_max=[5, 5, 5]")):
        r = rows[key]
        excess = "-" if r["rate_excess"] is None else f"{r['rate_excess']:.1e}"
        print(f"| {label} | {r['J']:.1f} | {', '.join(f'{v:.1f}' for v in r['tv'])} | {excess} | "
              f"{r['rate_conflicts']} | {r['solver_failures']} |")


if __name__ == "__main__":
    main()
