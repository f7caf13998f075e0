"""The README's main job: the paper's case study (Section V) with every controller, figures and a table.

``reproduce(out)`` runs each controller of :data:`PAPER_CONTROLLERS` that is available on the default
cart-arm scenario (50 s), writes one run directory per controller, the comparison figures (the
paper's figures 1-8 where the MPC is available: MPC against the nominal law, MPC against PD), a
Markdown table ``table.md`` and ``results.json``.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path

from ..controllers.registry import CONTROLLERS
from ..plotting import save_all
from ..runs import load_run, run_and_write, summary_line
from .claims import evaluate, report

#: controllers of the comparison, in the order of the table
PAPER_CONTROLLERS = ["mpc", "nominal", "pd", "pointwise"]
#: (figure folder, controllers compared) as in the paper: figs 1-4 and 5-8
COMPARISONS = [("mpc-vs-nominal", ["mpc", "nominal"]), ("mpc-vs-pd", ["mpc", "pd"]),
               ("nominal-vs-pd", ["nominal", "pd"])]


def _fmt(v: float | None, digits: int = 3) -> str:
    if v is None:
        return "-"
    return f"{v:.{digits}f}"


def table(summaries: dict) -> str:
    """A Markdown table of the metrics of every run ({controller: summary})."""
    names = list(summaries)
    first = summaries[names[0]]
    tasks = list(first["metrics"]["iae"])
    head = ["controller", "J", *[f"IAE {t}" for t in tasks], "effort", "max abs u",
            *[f"t1/2 {t} [s]" for t in tasks], "step median [ms]", "step p95 [ms]", "fallbacks"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name in names:
        s = summaries[name]
        m, tm = s["metrics"], s["timing"]
        halves = []
        for t in tasks:
            vals = [v for v in m["time_to_halve"].get(t, []) if v is not None]
            n_steps = len(m["time_to_halve"].get(t, []))
            halves.append(f"{sum(vals) / len(vals):.2f} ({len(vals)}/{n_steps})" if vals else "-")
        rows.append("| " + " | ".join([name, _fmt(m["J"], 1), *[_fmt(m["iae"][t]) for t in tasks],
                                       _fmt(m["effort"], 1), _fmt(max(m["max_abs_u"]), 2), *halves,
                                       _fmt(1e3 * tm["median_s"]), _fmt(1e3 * tm["p95_s"]),
                                       str(s["fallbacks"])]) + " |")
    note = ("\nt1/2: mean time to halve a set-point step's error, over the steps where it halved "
            "(halved/steps) before the next step.\n")
    return "\n".join(rows) + "\n" + note


def publish(out: Path, target: Path) -> list[Path]:
    """Copy the table, the results and the figures of ``out`` into ``target`` (for docs/)."""
    target = Path(target)
    written = []
    for src in [out / "table.md", out / "results.json", *sorted((out / "figures").rglob("*.png"))]:
        dst = target / src.relative_to(out)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        written.append(dst)
    return written


def reproduce(out: Path, overrides: Sequence[str] = (), duration: float | None = None, quiet: bool = False,
              progress: bool | str | None = None) -> dict:
    """Run the case study with every controller; write the runs, figures, table and results.

    Args:
        out: the output folder.
        overrides: ``KEY=VALUE`` parameter overrides of the cart-arm.
        duration: seconds (default: the scenario's 50 s).
        quiet: no progress lines.
        progress: see :func:`lexmpc.simulate`.

    A run that diverges or is interrupted ends the reproduction: its summary is returned (and its
    run folder written), the figures, table and results are not.

    Returns:
        {"summaries", "figures", "claims"}.
    """
    out = Path(out)
    summaries = {}
    for name in PAPER_CONTROLLERS:
        if name not in CONTROLLERS:
            continue
        summaries[name] = run_and_write("cart-arm", name, list(overrides), out / name, duration, quiet,
                                        progress=progress)
        print(summary_line(summaries[name], out / name))
        if summaries[name]["diverged"] or summaries[name]["interrupted"]:
            return {"summaries": summaries, "figures": {}}
    figures = {}
    for folder, pair in COMPARISONS:
        if all(c in summaries for c in pair):
            figures[folder] = [str(p) for p in save_all([out / c for c in pair], out / "figures" / folder)]
    text = table(summaries)
    results = {"summaries": summaries, "figures": figures}
    if all(c in summaries for c in ("mpc", "nominal", "pd")):
        claims = evaluate(load_run(out / "mpc"), load_run(out / "nominal"), load_run(out / "pd"))
        results["claims"] = claims
        text += "\nThe paper's claims, measured on this run (lexmpc/experiments/claims.py says how):\n\n"
        lines = report(claims).splitlines()
        text += "\n".join(line if line.startswith("    ") else f"- {line}" for line in lines) + "\n"
    (out / "table.md").write_text(text)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(text)
    return results
