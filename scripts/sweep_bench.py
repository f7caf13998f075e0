"""Throughput and overhead of ``lexmpc sweep`` on this machine (docs/sweeps.md).

1. The 40 cells of docs/sweeps/throughput.toml with 1 and with 2 workers (each into a fresh folder):
   wall time and the ratio.
2. The overhead per cell: the sweep's wall time per cell with 1 worker against the cells' own compute
   time (``wall_s``, the run inside the worker) and against a bare ``lexmpc run`` of the same cell (its
   own process, Python's start included), the median over a few cells.
3. With ``--thousand``: the 1000 nominal cells of docs/sweeps/nominal-1000.toml on 2 workers, wall time.

    python scripts/sweep_bench.py [--thousand] [--out runs/sweep-bench]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd

from lexmpc.experiments.study import Study
from lexmpc.experiments.sweep import sweep

ROOT = Path(__file__).resolve().parents[1]


def timed_sweep(study: Study, out: Path, workers: int) -> float:
    shutil.rmtree(out, ignore_errors=True)
    t0 = time.perf_counter()
    report = sweep(study, out, workers=workers, echo=lambda s: None)
    assert report.computed == report.cells and report.failed == 0, report
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--thousand", action="store_true", help="also the 1000-cell nominal study")
    ap.add_argument("--out", type=Path, default=Path("runs/sweep-bench"))
    args = ap.parse_args()
    results: dict = {}
    study = Study.load(ROOT / "docs/sweeps/throughput.toml")
    one = timed_sweep(study, args.out / "w1", 1)
    two = timed_sweep(study, args.out / "w2", 2)
    results["throughput"] = {"cells": len(study.cells()), "wall_1_worker_s": one, "wall_2_workers_s": two,
                             "ratio": one / two}
    print(f"{len(study.cells())} cells: 1 worker {one:.1f} s, 2 workers {two:.1f} s: {one / two:.2f}x")
    table = pd.read_parquet(args.out / "w1" / "results.parquet")
    per_cell = one / len(table)
    inside = float(table["wall_s"].mean())
    bare = []
    for _, row in table.groupby("controller").head(2).iterrows():
        cmd = [sys.executable, "-m", "lexmpc.cli", "run", "cart-arm", "--controller", row["controller"],
               "--duration", str(study.duration), "--set", f"plant.m1={row['plant.m1']!r}", "--progress", "none",
               "--out", str(args.out / "bare"), "--overwrite"] + (["--mode", "realtime"] if row["controller"] == "mpc"
                                                                   else [])
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        bare.append((time.perf_counter() - t0, row["wall_s"]))
    bare_s = float(np.mean([b for b, _ in bare]))
    bare_inside = float(np.mean([w for _, w in bare]))
    results["overhead"] = {"sweep_wall_per_cell_1_worker_s": per_cell, "cell_compute_mean_s": inside,
                           "sweep_overhead_per_cell_s": per_cell - inside,
                           "bare_lexmpc_run_s": bare_s, "same_cells_compute_s": bare_inside}
    print(f"per cell, 1 worker: {per_cell:.3f} s of sweep wall time against {inside:.3f} s computing the run "
          f"({per_cell - inside:.3f} s of overhead per cell); a bare `lexmpc run` of such a cell takes {bare_s:.2f} s "
          f"(its run {bare_inside:.3f} s inside the sweep)")
    if args.thousand:
        big = Study.load(ROOT / "docs/sweeps/nominal-1000.toml")
        wall = timed_sweep(big, args.out / "k1", 2)
        results["nominal_1000"] = {"cells": len(big.cells()), "wall_2_workers_s": wall,
                                   "cells_per_s": len(big.cells()) / wall}
        print(f"{len(big.cells())} nominal cells of 10 s on 2 workers: {wall:.1f} s "
              f"({len(big.cells()) / wall:.1f} cells/s)")
    (args.out).mkdir(parents=True, exist_ok=True)
    (args.out / "sweep_bench.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out / 'sweep_bench.json'}")


if __name__ == "__main__":
    main()
