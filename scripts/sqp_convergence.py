"""Does the SQP converge to the reference? Stationarity and distance to the reference per iteration.

On states of a nominal closed loop of the case study, level 1 and level 2 of Algorithm 1 are solved
(a) in the converged reference mode (CLARABEL, tight tolerances, up to 200 SQP iterations) and
(b) with OSQP at the default settings from the nominal warm start, recording after every iteration
the QP step |u_qp - u|_inf (zero exactly at a KKT point of the level's NLP) and the distance
|u - u_ref|_inf to the reference. Writes docs/figures/sqp_convergence.png and a JSON of the figures.

    python scripts/sqp_convergence.py [--out docs/figures] [--states 5]
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from lexmpc import LexMPC, Status, TaskSpace, load_problem
from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout
from lexmpc.controllers.mpc.level import Plan
from lexmpc.controllers.mpc.sqp import solve_sqp
from lexmpc.qp import QPSolver
from lexmpc.qp.settings import REFERENCE_SETTINGS


def levels_with_history(mpc, t, x, refs, solver, max_iter, tol, curvature=True):
    """Algorithm 1's levels at (t, x) with ``solver``; every iterate's U is kept per level."""
    system, hierarchy = mpc.system, mpc.hierarchy
    grid = Grid.build(t, mpc.h, mpc.N, refs, hierarchy.names)
    ts = TaskSpace(system, hierarchy, t, x, refs.at(t))
    X, U = nominal_rollout(system, mpc.nominal.kappa, x, grid, refs, mpc.substeps)
    out = []
    for level in mpc.levels:
        rows = level.rows(ts, U[0])
        nlp = level.nlp(grid, x, Plan(U, X))

        def slack(u0, rows=rows, level=level):
            return level.slack_cost(rows, u0)

        sol = solve_sqp(level.qp, solver, nlp, rows, U, slack, max_iter, tol, keep_iterates=True, curvature=curvature)
        out.append({"iterates": sol.iterates, "final": sol.U, "X": sol.X, "status": sol.status,
                    "qp_steps": sol.step_norms})
        U, X = out[-1]["final"], out[-1]["X"]
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/figures"))
    ap.add_argument("--states", type=int, default=5)
    args = ap.parse_args(argv)
    problem = load_problem("cart-arm", {"duration": 12.0})
    log = problem.simulate(problem.controller("nominal"), progress=False)
    _, refs = problem.scenario.validated(problem.system, problem.hierarchy)
    picks = np.linspace(0, len(log.t) - 1, args.states + 2).astype(int)[1:-1]
    mpc = LexMPC(problem.system, problem.hierarchy)
    results = []
    for k in picks:
        t, x = float(log.t[k]), log.x[k]
        ref = levels_with_history(mpc, t, x, refs, QPSolver("CLARABEL", REFERENCE_SETTINGS["CLARABEL"]), 200, 1e-10)
        run = levels_with_history(mpc, t, x, refs, QPSolver("OSQP"), 30, 1e-10)
        plain = levels_with_history(mpc, t, x, refs, QPSolver("OSQP"), 30, 1e-10, curvature=False)
        rec = {"t": t, "levels": []}
        for p, (r, s, g) in enumerate(zip(ref, run, plain), start=1):
            steps = [float(v) for v in s["qp_steps"]]               # |u_qp - u| of every QP: the KKT measure
            if r["status"] not in (Status.CONVERGED, Status.STALLED):
                raise SystemExit(f"the reference did not converge: {r['status'].value}")
            dist = [float(np.max(np.abs(u - r["final"]))) for u in s["iterates"]]
            dist_gn = [float(np.max(np.abs(u - r["final"]))) for u in g["iterates"]]
            rec["levels"].append({"p": p, "step": steps, "distance_to_reference": dist,
                                  "gauss_newton_only_distance": dist_gn,
                                  "reference_iterations": len(r["iterates"]) - 1})
            print(f"t = {t:5.2f} s, level {p}: {len(steps)} OSQP-SQP iterations, final |u - u_ref| = "
                  f"{dist[-1]:.2e} (reference: {len(r['iterates']) - 1} iterations); without the curvature "
                  f"term: {len(dist_gn) - 1} iterations, |u - u_ref| = {dist_gn[-1]:.2e} ({g['status'].value})")
        results.append(rec)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sqp_convergence.json").write_text(json.dumps(results, indent=1))
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, grid = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    axes, kkt_axes = grid[0], grid[1]
    for i, rec in enumerate(results):
        for lv, ax in zip(rec["levels"], axes):
            line, = ax.semilogy(np.arange(len(lv["distance_to_reference"])),
                                np.maximum(lv["distance_to_reference"], 1e-16), marker="o", ms=3,
                                label=f"t = {rec['t']:.1f} s")
            ax.semilogy(np.arange(len(lv["gauss_newton_only_distance"])),
                        np.maximum(lv["gauss_newton_only_distance"], 1e-16), ls=":", color=line.get_color(),
                        label="without curvature term" if i == 0 else None)
        for lv, ax in zip(rec["levels"], kkt_axes):
            ax.semilogy(np.arange(1, len(lv["step"]) + 1), np.maximum(lv["step"], 1e-16), marker="o", ms=3)
    for p, ax in enumerate(axes, start=1):
        ax.set_title(f"level {p}: OSQP-SQP against the CLARABEL reference")
        ax.axhline(1e-5, color="k", lw=0.8, ls="--")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel(r"$\|u - u_{\mathrm{ref}}\|_\infty$")
    for p, ax in enumerate(kkt_axes, start=1):
        ax.set_title(f"level {p}: KKT measure (QP step) of the OSQP-SQP")
        ax.set_xlabel("SQP iteration")
        ax.grid(True, which="both", alpha=0.3)
    kkt_axes[0].set_ylabel(r"$\|u_{qp} - u\|_\infty$ (0 exactly at a KKT point)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "sqp_convergence.png", dpi=120)
    print(f"wrote {args.out / 'sqp_convergence.png'}")


if __name__ == "__main__":
    main()
