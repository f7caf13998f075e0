"""Why the paper's MPC chatters, measured (docs/mpc.md, section 7).

    python scripts/chatter_analysis.py                      # 20 s of the case study, about 6 minutes
    python scripts/chatter_analysis.py --duration 10 --jobs 1

1. **Closed loops**: the paper's formulation (rate_weight = 0) and remedies (a larger phi, a smaller
   slack weight nu, the rate term), each over ``--duration`` seconds: J and the total variation of u.
2. **Rows at chattering steps**: in the paper's closed loop, how often each first-step row is active
   (the next level's slacked CLF row, the terminal bounds, the SQP's iteration cap) at steps where
   |u_k - u_{k-1}|_1 > 1 against the calm steps, and which share of the input change lies in the
   free direction of level 2's first input (the null space of its hard rows).
3. **u*(x) between neighbouring states**: in the paper's closed loop and in the rate term's, each at
   its own worst chattering step between 5 and 10 s, the input of fresh controllers (converged mode,
   the loop's own previous input u_{k-1}) at states on the segment x_k -> x_{k+1}.
4. **Curvature**: at those states, the eigenvalues of each level's QP Hessian in the inputs (the
   states eliminated through the linearized model), and the curvature left for u_0 when u_1..u_{N-1}
   re-optimize (the Schur complement), against phi h, the rate term's w / dt and the slacked row's
   nu |G_s|^2.

Writes docs/figures/chatter/*.png and docs/figures/chatter/chatter.json; prints the tables.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "docs" / "figures" / "chatter"
PAPER = ["rate_weight=0"]
RATE = 0.01

#: label: (problem overrides, MPC options)
REMEDIES = {
    "paper (phi = 0.1, nu = 1e3)": (PAPER, {}),
    "phi = 1": (PAPER, {"input_weight": 1.0}),
    "phi = 10": (PAPER, {"input_weight": 10.0}),
    "nu = 10": (PAPER + ["nu.cart=10", "nu.ee=10", "nu.theta1=10"], {}),
    f"rate_weight = {RATE}": ([f"rate_weight={RATE}"], {}),
}


def closed_loop(job: tuple[str, float]) -> dict:
    """One remedy's closed loop: J, total variation, and (for the paper's) the per-step row activity."""
    import lexmpc as lm
    from lexmpc.controllers.rows import first_step_rows
    from lexmpc.runs import summarize
    from lexmpc.tasks.taskspace import TaskSpace

    label, duration = job
    overrides, options = REMEDIES[label]
    problem = lm.load_problem("cart-arm", overrides + [f"duration={duration}"])
    log = problem.simulate(problem.controller("mpc", **options), progress="none")
    out = {"label": label, "J": summarize(problem, log)["metrics"]["J"],
           "tv": np.abs(np.diff(log.u, axis=0)).sum(axis=0).tolist(), "failures": log.failures,
           "t": log.t.tolist(), "x": log.x.tolist(), "u": log.u.tolist()}
    if not label.startswith("paper"):
        return out
    refs, h = problem.references(), problem.hierarchy
    rows = []
    for k, r in enumerate(log.results):
        lv = r.levels
        soft = [bool(np.any(l.soft_residuals > 1e-9)) if l.soft_residuals is not None else False for l in lv]
        term = [bool(np.any(l.terminal_margin < 1e-6)) if l.terminal_margin is not None else False for l in lv]
        capped = [l.status is lm.Status.MAX_ITER for l in lv]
        free = None
        if k > 0 and lv[0].u0 is not None:
            ts = TaskSpace(problem.system, h, log.t[k], log.x[k], refs.at(log.t[k]))
            G = first_step_rows(ts, h, 2, lv[0].u0).Gh
            n = np.linalg.svd(G)[2][-1]                    # the free direction of level 2's u_0
            du = log.u[k] - log.u[k - 1]
            free = float((n @ du) ** 2 / max(du @ du, 1e-300))
        rows.append({"soft": soft, "terminal": term, "capped": capped, "free": free})
    out["steps"] = rows
    return out


def activity(paper: dict, threshold: float) -> dict:
    """Shares of chattering and calm steps with each row active."""
    u = np.asarray(paper["u"])
    jump = np.r_[0.0, np.abs(np.diff(u, axis=0)).sum(axis=1)]
    chat = jump > threshold
    steps = paper["steps"]

    def share(mask: np.ndarray, key: str, level: int) -> float:
        vals = [s[key][level] for s, m in zip(steps, mask) if m and len(s[key]) > level]
        return float(np.mean(vals)) if vals else float("nan")

    out: dict = {"threshold": threshold, "chattering_steps": int(chat.sum()), "calm_steps": int((~chat).sum())}
    for name, key, level in [("level 1: level 2's CLF row slacked", "soft", 0),
                             ("level 2: level 3's CLF row slacked", "soft", 1),
                             ("level 1: a terminal bound active", "terminal", 0),
                             ("level 2: a terminal bound active", "terminal", 1),
                             ("level 1: SQP at its iteration cap", "capped", 0),
                             ("level 2: SQP at its iteration cap", "capped", 1)]:
        out[name] = (share(chat, key, level), share(~chat, key, level))
    free = np.array([s["free"] if s["free"] is not None else np.nan for s in steps])
    out["share of |du|^2 in level 2's free direction"] = (float(np.nanmedian(free[chat])),
                                                          float(np.nanmedian(free[~chat & (jump > 1e-3)])))
    return out


def worst_step(loop: dict, window: tuple[float, float]) -> int:
    """The step of the largest |u_k - u_{k-1}|_1 in the window."""
    t, u = np.asarray(loop["t"]), np.asarray(loop["u"])
    jump = np.r_[0.0, np.abs(np.diff(u, axis=0)).sum(axis=1)]
    idx = np.nonzero((t >= window[0]) & (t < window[1]))[0]
    return int(idx[np.argmax(jump[idx])])


def segment(loop: dict, overrides: list[str], k: int, points: int) -> dict:
    """Fresh controllers' inputs (converged mode) at states between x_k and x_{k+1} of a closed loop,
    with that loop's previous input u_{k-1} (the rate term's first-step terms start from it)."""
    import lexmpc as lm

    t, x, u = (np.asarray(loop[key]) for key in ("t", "x", "u"))
    s = np.linspace(0.0, 1.0, points)
    problem = lm.load_problem("cart-arm", overrides)
    refs = problem.references()
    us = []
    for si in s:
        mpc = problem.controller("mpc", mode="converged")
        mpc.set_previous_input(float(t[k - 1]), u[k - 1])
        us.append(mpc.step(float(t[k]), (1 - si) * x[k] + si * x[k + 1], refs).u.tolist())
    us_arr = np.asarray(us)
    return {"k": k, "t": float(t[k]), "s": s.tolist(), "u": us,
            "closed_loop_jump": np.abs(u[k + 1] - u[k]).tolist(),
            "max_neighbour_change": float(np.max(np.abs(np.diff(us_arr, axis=0)))),
            "spread": (us_arr.max(axis=0) - us_arr.min(axis=0)).tolist()}


def curvature(loop: dict, overrides: list[str], k: int) -> dict:
    """Eigenvalues of each level's QP Hessian in u at step k of a closed loop, the curvature left for
    u_0 (the Schur complement) and the slacked row's nu |G_s|^2."""
    import lexmpc as lm
    from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout, rollout
    from lexmpc.controllers.mpc.level import Plan
    from lexmpc.tasks.taskspace import TaskSpace

    t, x, u = float(loop["t"][k]), np.asarray(loop["x"][k]), np.asarray(loop["u"])
    problem = lm.load_problem("cart-arm", overrides)
    refs, system, hier = problem.references(), problem.system, problem.hierarchy
    mpc = problem.controller("mpc", mode="converged")
    mpc.set_previous_input(float(loop["t"][k - 1]), u[k - 1])
    rates = mpc.step_rates(t)
    mpc.step(t, x, refs)
    grid = Grid.build(t, mpc.h, mpc.N, refs, hier.names)
    ts = TaskSpace(system, hier, t, x, refs.at(t))
    X0, U0 = nominal_rollout(system, mpc.warm_law.kappa, x, grid, refs, mpc.substeps, rates)
    above = Plan(U0, X0)
    out: dict = {"phi_h": mpc.phi * mpc.h, "levels": []}
    nu = system.nu
    for level in mpc.levels:
        solved = level.last_solution
        if solved is None:
            raise RuntimeError(f"level {level.p} did not solve at the analysed state")
        data = level.build(ts, grid, x, above, rates=rates)
        U, mu = solved
        X = rollout(system, x, U, mpc.h, mpc.substeps)
        lin = data.nlp.linearize(X, U, np.zeros(len(hier.tasks)) if mu is None else mu)
        H = _hessian(lin, mpc.N, system.nx, nu, mpc.phi * mpc.h, rates)
        S0 = H[:nu, :nu] - H[:nu, nu:] @ np.linalg.solve(H[nu:, nu:], H[nu:, :nu])
        Gs = data.rows.Gs
        out["levels"].append({"p": level.p, "eigenvalues": np.linalg.eigvalsh(H).tolist(),
                              "u0_curvature": np.linalg.eigvalsh(S0).tolist(),
                              "slack_curvature": float(np.sum(level.slack_weights[:, None] * Gs**2))
                              if Gs.size else 0.0})
        above = Plan(U, X)
    return out


def _hessian(lin, N: int, nx: int, nu: int, phi_h: float, rates) -> np.ndarray:
    """The QP's Hessian in u (x eliminated: x = G u + g through the linearized dynamics)."""
    A, B = lin.A, lin.B
    G = np.zeros((N * nx, N * nu))
    for i in range(N):                         # x_{i+1} = A_i x_i + B_i u_i
        if i > 0:
            G[i * nx:(i + 1) * nx] = A[i] @ G[(i - 1) * nx:i * nx]
        G[i * nx:(i + 1) * nx, i * nu:(i + 1) * nu] += B[i]
    E = np.zeros((N * lin.E.shape[1], N * nx))
    for i in range(N):
        E[i * lin.E.shape[1]:(i + 1) * lin.E.shape[1], i * nx:(i + 1) * nx] = lin.E[i]
    Q = E.T @ E
    Q[-nx:, -nx:] += lin.R.T @ lin.R
    H = G.T @ Q @ G + phi_h * np.eye(N * nu)
    if rates is not None and rates.rates.has_cost:
        w = rates.rates.weight
        D = np.kron(np.diff(np.eye(N), axis=0), np.eye(nu)) * np.tile(np.sqrt(w / rates.h), N - 1)[:, None]
        H += D.T @ D
        H[:nu, :nu] += np.diag(rates.first_weight() ** 2)
    return H


#: the two formulations compared at their own worst chattering step: (REMEDIES label, overrides)
FORMS = {"paper": (next(iter(REMEDIES)), PAPER), "rate": (f"rate_weight = {RATE}", [f"rate_weight={RATE}"])}
NAMES = {"paper": "paper's formulation", "rate": f"rate_weight = {RATE}"}


def figures(seg: dict, curv: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    OUT.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), sharex=True)
    inputs = ["u0: force [N]", "u1: tau1 [N m]", "u2: tau2 [N m]"]
    for j, ax in enumerate(axes):
        for name, style in (("paper", "o-"), ("rate", "s-")):
            ax.plot(seg[name]["s"], np.asarray(seg[name]["u"])[:, j], style, ms=3,
                    label=f"{NAMES[name]} (t = {seg[name]['t']:.2f} s)")
        ax.set_title(inputs[j])
        ax.set_xlabel("state x_k + s (x_k+1 - x_k)")
    axes[0].legend(fontsize=7)
    fig.suptitle("The MPC's input at states between two neighbouring states of its own closed loop "
                 "(its worst chattering step, converged SQP)", fontsize=10)
    fig.tight_layout()
    fig.savefig(OUT / "neighbours.png", dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for i, ax in enumerate(axes):
        for name, style in (("paper", "o"), ("rate", "s")):
            ev = np.sort(curv[name]["levels"][i]["eigenvalues"])
            ax.semilogy(np.arange(ev.size), ev, style, ms=3, label=NAMES[name])
        ax.axhline(curv["paper"]["phi_h"], color="k", lw=0.8, ls=":", label="phi h")
        ax.set_title(f"level {i + 1}")
        ax.set_xlabel("eigenvalue index")
    axes[0].set_ylabel("eigenvalue of the QP Hessian in u")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "spectrum.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--threshold", type=float, default=1.0, help="a chattering step: |u_k - u_k-1|_1 above this")
    ap.add_argument("--points", type=int, default=21)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        loops = {}
        for out in pool.map(closed_loop, [(label, args.duration) for label in REMEDIES]):
            loops[out["label"]] = out
            print(f"done: {out['label']}", file=sys.stderr, flush=True)
    paper = loops[FORMS["paper"][0]]
    print(f"\n## Closed loops, cart-arm, {args.duration:g} s\n")
    print("| formulation | J | total variation of u | failures |\n| --- | --- | --- | --- |")
    for label, out in loops.items():
        print(f"| {label} | {out['J']:.1f} | {', '.join(f'{v:.1f}' for v in out['tv'])} "
              f"(sum {sum(out['tv']):.0f}) | {out['failures']} |")
    act = activity(paper, args.threshold)
    print(f"\n## Rows at chattering steps of the paper's loop (|du|_1 > {args.threshold:g}: "
          f"{act['chattering_steps']} steps; calm: {act['calm_steps']})\n")
    print("| what | chattering steps | calm steps |\n| --- | --- | --- |")
    for key, val in act.items():
        if isinstance(val, tuple):
            print(f"| {key} | {val[0]:.2f} | {val[1]:.2f} |")
    window = (5.0, min(10.0, args.duration))
    seg, curv = {}, {}
    for name, (label, overrides) in FORMS.items():
        k = worst_step(loops[label], window)
        seg[name] = segment(loops[label], overrides, k, args.points)
        curv[name] = curvature(loops[label], overrides, k)
    print(f"\n## u*(x) between x_k and x_k+1 at each loop's worst step in {window} s ({args.points} states)\n")
    for name in FORMS:
        sg = seg[name]
        print(f"{NAMES[name]}, t = {sg['t']:.2f} s: closed-loop jump |u_k+1 - u_k| "
              f"{np.round(sg['closed_loop_jump'], 3).tolist()}; u*(x) over the segment: spread "
              f"{np.round(sg['spread'], 3).tolist()}, largest change between neighbours "
              f"{sg['max_neighbour_change']:.3f}")
    print("\n## Curvature at those states\n")
    for name in FORMS:
        for lv in curv[name]["levels"]:
            ev = np.sort(lv["eigenvalues"])
            print(f"{NAMES[name]}, level {lv['p']}: smallest Hessian eigenvalues {np.round(ev[:4], 5).tolist()}, "
                  f"largest {ev[-1]:.3g}; curvature left for u_0 {np.round(lv['u0_curvature'], 5).tolist()}; "
                  f"phi h = {curv[name]['phi_h']:.3g}; slacked row nu |G_s|^2 = {lv['slack_curvature']:.3g}")
    figures(seg, curv)
    OUT.mkdir(parents=True, exist_ok=True)
    summary = {"duration": args.duration, "closed_loops": {k: {kk: v[kk] for kk in ("J", "tv", "failures")}
                                                            for k, v in loops.items()},
               "activity": act, "segment": seg, "curvature": curv}
    (OUT / "chatter.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"\nwrote {OUT}/neighbours.png, spectrum.png, chatter.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
