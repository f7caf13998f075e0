"""The README's main job: the paper's case study (Section V) with every controller, figures and a table.

``reproduce(out)`` runs each controller of :data:`PAPER_CONTROLLERS` that is available on the default
cart-arm scenario (50 s), writes one run directory per controller, the comparison figures (the
paper's figures 1-8 where the MPC is available: MPC against the nominal law, MPC against PD), a
Markdown table ``table.md`` and ``results.json``.
"""
from __future__ import annotations

import json
from pathlib import Path

from .controllers import CONTROLLERS

#: controllers of the comparison, in the order of the table
PAPER_CONTROLLERS = ["mpc", "nominal", "pd", "pointwise"]
#: (figure folder, controllers compared) as in the paper: figs 1-4 and 5-8
COMPARISONS = [("mpc-vs-nominal", ["mpc", "nominal"]), ("mpc-vs-pd", ["mpc", "pd"]),
               ("nominal-vs-pd", ["nominal", "pd"])]


def _fmt(v, digits=3):
    if v is None:
        return "-"
    return f"{v:.{digits}f}"


def table(summaries: dict) -> str:
    """A Markdown table of the metrics of every run."""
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
    import shutil
    target = Path(target)
    written = []
    for src in [out / "table.md", out / "results.json", *sorted((out / "figures").rglob("*.png"))]:
        dst = target / src.relative_to(out)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, dst)
        written.append(dst)
    return written


def reproduce(out: Path, overrides=(), duration=None, quiet=False) -> dict:
    from .cli import _report, run_one
    from .plots import save_all

    out = Path(out)
    summaries = {}
    for name in PAPER_CONTROLLERS:
        if name not in CONTROLLERS:
            continue
        summaries[name] = run_one("cart-arm", name, list(overrides), out / name, duration, quiet)
        _report(summaries[name], out / name)
    figures = {}
    for folder, pair in COMPARISONS:
        if all(c in summaries for c in pair):
            figures[folder] = [str(p) for p in save_all([out / c for c in pair], out / "figures" / folder)]
    text = table(summaries)
    results = {"summaries": summaries, "figures": figures}
    if all(c in summaries for c in ("mpc", "nominal", "pd")):
        from .claims import evaluate, report
        from .plots import load_run
        claims = evaluate(*(load_run(out / c) for c in ("mpc", "nominal", "pd")))
        results["claims"] = claims
        text += "\nThe paper's claims, measured on this run (lexmpc/claims.py says how):\n\n"
        text += "\n".join(line if line.startswith("    ") else f"- {line}" for line in report(claims).splitlines()) + "\n"
    (out / "table.md").write_text(text)
    (out / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(text)
    return results
