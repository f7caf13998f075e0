"""The headline figures of every kept ``lexmpc bench`` run, one row each, printed from the result files
(docs/bench/runs-of-the-day/run*.json, then the published docs/bench/bench.json), so that the history
of docs/bench/runs-of-the-day/README.md is what the runs measured.

    python scripts/bench_history.py [FOLDER] [PUBLISHED]

Columns (median ms per step unless said): the case study's realtime mode (and its p99), the codegen
and converged modes, the rti mode's feedback latency, the IPOPT reference over the converged mode
(cold, on the same states), the growth N = 100 / N = 25 of the realtime mode's closed loops, the Panda's
realtime mode without and with the URDF's joint limits, and the machine's speed probe (a fixed Python
loop timed at the start, after the modes and at the end of the run; lower is faster). A run that did
not measure a column shows "-".
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
COLUMNS = ("run", "realtime (p99)", "codegen", "converged", "rti feedback", "IPOPT / converged",
           "growth N100/N25", "Panda", "Panda, joint limits", "speed probe [s]")


def _get(d: Any, *path: str) -> Any:
    for key in path:
        if not isinstance(d, dict) or key not in d:
            return None
        d = d[key]
    return d


def _ms(v: Any, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def row(name: str, b: dict) -> str:
    """One run's row of the table."""
    modes = b.get("modes", {})
    rt = _get(modes, "realtime", "timing")
    realtime = "-" if rt is None else f"{rt['median_ms']:.2f} ({rt['p99_ms']:.2f})"
    probe = b.get("speed_probe_s") or {}
    ipopt = _get(b, "reference", "ratio_ipopt_over_converged_cold")
    cells = [name, realtime, _ms(_get(modes, "codegen", "timing", "median_ms")),
             _ms(_get(modes, "converged", "timing", "median_ms"), 1),
             _ms(_get(modes, "rti", "latency", "median_ms")),
             "-" if ipopt is None else f"{ipopt:.1f}x",
             _ms(_get(b, "growth", "ratio_N100_over_N25"), 1),
             _ms(_get(b, "panda", "timing", "median_ms"), 1),
             _ms(_get(b, "panda", "joint_limits", "timing", "median_ms"), 1),
             " / ".join(f"{probe[k]:.3f}" for k in ("start", "after_modes", "end") if k in probe) or "-"]
    return "| " + " | ".join(cells) + " |"


def table(folder: Path, published: Path | None) -> list[str]:
    """The table's lines: the runs of ``folder`` in their order, then ``published``."""
    files = sorted(folder.glob("run*.json"), key=lambda p: int(re.findall(r"\d+", p.stem)[0]))
    out = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    out += [row(p.stem, json.loads(p.read_text())) for p in files]
    if published is not None and published.exists():
        out.append(row("published", json.loads(published.read_text())))
    return out


def main(argv: list[str]) -> None:
    folder = Path(argv[0]) if argv else ROOT / "docs" / "bench" / "runs-of-the-day"
    published = Path(argv[1]) if len(argv) > 1 else ROOT / "docs" / "bench" / "bench.json"
    print("\n".join(table(folder, published)))


if __name__ == "__main__":
    main(sys.argv[1:])
