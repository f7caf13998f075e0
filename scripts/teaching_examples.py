"""Run the teaching examples with every controller and draw their figures (docs/examples.md).

    python scripts/teaching_examples.py [--out docs/examples] [--controllers nominal,pd,pointwise,mpc]
                                        [--examples point-mass,planar-arm,cart-chain,planar-circle]
                                        [--set KEY=VALUE ...]

Each example runs its default scenario with each controller (the MPC in its realtime mode), writes the
run directories under runs/examples/NAME/ and the figures under OUT/NAME/, and prints how long it took.
For the circle (planar-circle) it also draws the end-effector path against the circle and the tracking
error |y_ee - y_d| over time, and prints the error's RMS and maximum after the first period:

    e(t) = |y_ee(t) - y_d(t)|,   RMS = sqrt(mean_{t >= period} e^2),   max = max_{t >= period} e
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from lexmpc.plotting import pyplot, save_all
from lexmpc.runs import load_run, run_and_write

EXAMPLES = ["point-mass", "planar-arm", "cart-chain", "planar-circle"]


def tracking_errors(run, period: float) -> tuple[float, float]:
    """(RMS, max) of e = |y_ee - y_d| over t >= period (after the first revolution)."""
    e = np.linalg.norm(run.y["ee"] - run.yd["ee"], axis=1)[run.t >= period - 1e-9]
    return float(np.sqrt(np.mean(e**2))), float(np.max(e))


def circle_figures(dirs, out: Path) -> list[Path]:
    """circle_path.png (the end-effector path against the circle, one panel per controller) and
    circle_error.png (e(t) = |y_ee - y_d| for every controller)."""
    plt = pyplot()
    runs = [load_run(d) for d in dirs]
    fig, axes = plt.subplots(1, len(runs), figsize=(3.2 * len(runs), 3.4), squeeze=False)
    for i, (ax, r) in enumerate(zip(axes[0], runs)):
        ax.plot(r.yd["ee"][:, 0], r.yd["ee"][:, 1], "k--", lw=1.0, label="circle $y_d$")
        ax.plot(r.y["ee"][:, 0], r.y["ee"][:, 1], color=f"C{i}", lw=1.3, label="end effector")
        ax.plot(*r.y["ee"][0], "o", color=f"C{i}", ms=4)
        ax.set_title(r.controller)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x_ee [m]")
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("y_ee [m]")
    axes[0, 0].legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig2, ax2 = plt.subplots(figsize=(8.0, 3.2))
    for i, r in enumerate(runs):
        ax2.semilogy(r.t, np.linalg.norm(r.y["ee"] - r.yd["ee"], axis=1) + 1e-6, color=f"C{i}", lw=1.2,
                     label=r.controller)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("|y_ee - y_d| [m]")
    ax2.grid(True, alpha=0.3)
    ax2.legend(loc="best", fontsize="small")
    fig2.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "circle_path.png", out / "circle_error.png"]
    for f, path in zip((fig, fig2), paths):
        f.savefig(path, dpi=120, bbox_inches="tight")
        plt.close(f)
    return paths


def report_circle(dirs, out: Path) -> list[Path]:
    """Print the tracking errors after the first period per controller; draw the circle figures."""
    for d in dirs:
        run = load_run(d)
        rms, peak = tracking_errors(run, run.summary["parameters"]["period"])
        print(f"  planar-circle / {run.controller}: tracking error after the first period: RMS {1e3 * rms:.1f} mm, "
              f"max {1e3 * peak:.1f} mm; fallbacks {run.summary['fallbacks']}, failures {run.summary['failures']}")
    return circle_figures(dirs, out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/examples"))
    ap.add_argument("--controllers", default="nominal,pd,pointwise,mpc")
    ap.add_argument("--runs", type=Path, default=Path("runs/examples"))
    ap.add_argument("--examples", default=",".join(EXAMPLES), help="comma-separated subset of " + ", ".join(EXAMPLES))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="parameter override for every example run (as in lexmpc run --set)")
    args = ap.parse_args(argv)
    for name in args.examples.split(","):
        t0 = time.perf_counter()
        dirs = []
        for ctrl in args.controllers.split(","):
            options = {"mode": "realtime"} if ctrl == "mpc" else {}
            run_and_write(name, ctrl, args.set, args.runs / name / ctrl, quiet=True, options=options)
            dirs.append(args.runs / name / ctrl)
        figs = save_all(dirs, args.out / name)
        if name == "planar-circle":
            figs += report_circle(dirs, args.out / name)
        print(f"{name}: {time.perf_counter() - t0:.1f} s for {len(dirs)} controllers; figures: "
              + ", ".join(str(f) for f in figs))


if __name__ == "__main__":
    main()
