"""``lexmpc sweep``: the cells of a study (lexmpc/experiments/study.py) as tasks on Dask.

    DIR/cells/KEY.json    one finished cell (its row), written when it finishes: what a resumed study
                          skips (KEY: the hash of the cell's spec, Cell.key)
    DIR/results.parquet   one row per finished cell of the study, the same as DIR/results.csv
    DIR/results.csv       columns: controller, every swept key under its own name, sample, seed,
                          key, status (ok | diverged | failed), message, J, iae.TASK, effort,
                          max_abs_u.K, time_to_halve.TASK, step_median_s, step_p99_s, wall_s, steps,
                          failures, fallbacks, solver_failures, deadline_hits
    DIR/study.json        the study as read, its cell count, the versions used, when it ran
    DIR/runs/KEY/         each cell's run folder (trajectory.csv, summary.json), with --keep-runs

A cell never stops the study: a run that diverges is a row with status "diverged", one that raises a
row with status "failed" and the error. A worker that dies has its cells run again elsewhere (Dask
retries them, ``distributed.scheduler.allowed-failures``); a cell whose worker dies every time is a
failed row of this run's table, but not a finished cell: the next run of the study tries it again.
Ctrl-C (or SIGTERM) stops the study and writes the table of the cells finished so far; the same
command then runs only the cells left.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import MissingExtraError, SpecError, describe
from .study import Cell, Study

log = logging.getLogger("lexmpc")

#: the table's columns before the swept keys' and after them (the metrics follow)
FIRST_COLUMNS = ("controller",)
CELL_COLUMNS = ("sample", "seed", "key", "status", "message")
#: threads the numerical libraries of a worker may use (one process per core)
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def require_sweep() -> None:
    """Refuse early, naming the extra, when Dask, pandas or pyarrow is missing."""
    for module, package in (("dask.distributed", "dask[distributed]"), ("pandas", "pandas"), ("pyarrow", "pyarrow")):
        try:
            __import__(module)
        except ImportError:
            raise MissingExtraError(package, "sweep", "lexmpc sweep") from None


# ----- one cell, on a worker -----------------------------------------------------------------------
def run_cell(spec: dict, keep: str | None = None) -> dict:
    """Run one cell (a spec of :meth:`Cell.spec`) and return its row's results; never raises.

    Args:
        spec: problem, controller, options, overrides.
        keep: a folder to write the run into (``--keep-runs``), or None.

    Returns:
        {status, message, metrics..., timing..., counts...}.
    """
    from ..problem.discovery import load_problem
    from ..runs import write_run

    t0 = time.perf_counter()
    try:
        problem = load_problem(spec["problem"], spec["overrides"])
        controller = problem.controller(spec["controller"], **spec["options"])
        result = problem.simulate(controller, progress=False)
        row: dict[str, Any] = {"status": "diverged" if result.diverged else "ok", "message": result.stop_reason}
        row.update(flat_metrics(result.metrics(problem.params.get("phi", 0.1))))
        steps = np.asarray(result.step_time[1:] if len(result.step_time) > 1 else result.step_time, float)
        row.update({"step_median_s": float(np.median(steps)), "step_p99_s": float(np.percentile(steps, 99)),
                    "steps": int(len(result.t)), "failures": int(result.failures),
                    "fallbacks": int(result.fallbacks), "deadline_hits": int(result.deadline_hits),
                    "solver_failures": int(sum(r.solver_failures for r in result.results))})
        if keep is not None:
            write_run(problem, result, keep, spec["options"])
    except Exception as exc:            # the cell's failure is its row, never the study's
        row = {"status": "failed", "message": describe(exc)}
    row["wall_s"] = time.perf_counter() - t0
    return row


def flat_metrics(metrics: dict) -> dict:
    """The metrics of summary.json as flat columns: J, effort, iae.TASK, max_abs_u.K, time_to_halve.TASK
    (the first set-point step's; NaN when it never halves).
    """
    out: dict[str, Any] = {"J": float(metrics["J"]), "effort": float(metrics["effort"])}
    for task, v in metrics["iae"].items():
        out[f"iae.{task}"] = float(v)
    for k, v in enumerate(metrics["max_abs_u"]):
        out[f"max_abs_u.{k}"] = float(v)
    for task, v in metrics["time_to_halve"].items():
        first = v[0] if isinstance(v, list) and v else v
        out[f"time_to_halve.{task}"] = float("nan") if first is None else float(first)
    return out


# ----- the study ------------------------------------------------------------------------------------
@dataclass
class SweepReport:
    """What a sweep did.

    Attributes:
        cells: the study's cells.
        skipped: finished before (resumed).
        computed: run now.
        failed: rows with status "failed" (of all finished cells).
        diverged: rows with status "diverged".
        interrupted: the sweep was stopped before every cell finished.
        wall_s: seconds of this sweep.
        table: the results table's path (Parquet), or None when no cell has finished.
    """

    cells: int
    skipped: int
    computed: int
    failed: int
    diverged: int
    interrupted: bool
    wall_s: float
    table: Path | None


def dry_run(study: Study, out: Path, echo: Callable[[str], None] = print) -> int:
    """Print the cells (and which are finished already); returns how many are left."""
    cells = study.cells()
    done = _finished(out)
    echo(f"{study.name}: {len(cells)} cells = {len(study.controllers)} controllers x {study.points} grid points x "
         f"{study.samples} samples; {sum(c.key(study) in done for c in cells)} finished in {out}")
    for c in cells:
        state = "done" if c.key(study) in done else "todo"
        values = ", ".join(f"{k}={_short(v)}" for k, v in c.values.items())
        echo(f"  {c.key(study)} {state} {c.controller:<10} sample {c.sample:<3} seed {c.seed:<10} {values}")
    return sum(c.key(study) not in done for c in cells)


def sweep(study: Study, out: Path, workers: int | None = None, scheduler: str | None = None,
          keep_runs: bool = False, echo: Callable[[str], None] = print,
          progress: Callable[[dict], None] | None = None) -> SweepReport:
    """Run the study's unfinished cells on Dask and write the results (module docstring).

    Args:
        study: the study.
        out: the study's folder (created; a folder of a study with other cells is fine: cells are
            named by their spec, and the table holds this study's).
        workers: processes of the local cluster (default: the cores); refused with ``scheduler``.
        scheduler: the address of a running Dask scheduler (``tcp://host:8786``) instead.
        keep_runs: write each cell's run folder under ``out/runs/KEY``.
        echo: where the messages go.
        progress: called with {done, failed, diverged, running, queued, left, total, rate, eta_s} as
            cells finish.

    Returns:
        The :class:`SweepReport`.
    """
    require_sweep()
    from dask.distributed import Client, LocalCluster, as_completed

    if workers is not None and scheduler is not None:
        raise SpecError("--workers", "give --workers (a local cluster) or --scheduler (a running one), not both")
    out = Path(out)
    (out / "cells").mkdir(parents=True, exist_ok=True)
    logging.getLogger("distributed").setLevel(logging.WARNING)     # Dask's own INFO lines are not ours
    cells = study.cells()
    specs = {c.key(study): (c, c.spec(study)) for c in cells}
    if len(specs) != len(cells):
        raise SpecError("grid", "two cells of the study are the same run (a value repeated in [grid]?)")
    done = _finished(out)
    todo = [k for k in specs if k not in done]
    write_study(study, out, len(cells))
    echo(f"{study.name}: {len(cells)} cells, {len(cells) - len(todo)} finished before, {len(todo)} to run")
    t0 = time.perf_counter()
    computed, interrupted = 0, False
    if todo:
        cluster = None
        client = None
        try:
            if scheduler is None:
                n = workers or os.cpu_count() or 1
                cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       silence_logs=logging.ERROR, env=WORKER_ENV)
                client = Client(cluster)
            else:
                try:
                    client = Client(scheduler, timeout=10)
                except (OSError, TimeoutError, ValueError) as exc:
                    raise SpecError("--scheduler", f"cannot reach a Dask scheduler at {scheduler!r} "
                                                   f"({describe(exc)}); start one, or give --workers") from None
            keep = {k: str(out / "runs" / k) if keep_runs else None for k in todo}
            futures = {client.submit(run_cell, specs[k][1], keep[k], key=f"cell-{k}", pure=False): k for k in todo}
            slots = max(1, sum(client.nthreads().values()))      # cells that can run at once
            pending = len(futures)
            for future in as_completed(futures):
                k = futures[future]
                try:
                    row = future.result()
                    _write_cell(out, k, row)
                except Exception as exc:       # the worker died every time Dask tried it: a row of this
                    row = {"status": "failed",  # table, not a finished cell (the next run tries it again)
                           "message": f"the worker running it died ({describe(exc)})", "wall_s": float("nan")}
                done[k] = row
                computed += 1
                pending -= 1
                if progress is not None:
                    progress(_counts(done, specs, min(slots, pending), pending - min(slots, pending), computed,
                                     time.perf_counter() - t0))
        except KeyboardInterrupt:
            interrupted = True
            echo(f"interrupted: {computed} cells run now, {len(todo) - computed} left; the same command runs them")
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
    table = write_table(study, out, specs, done)
    rows = [done[k] for k in specs if k in done]
    report = SweepReport(cells=len(cells), skipped=len(cells) - len(todo), computed=computed,
                         failed=sum(r["status"] == "failed" for r in rows),
                         diverged=sum(r["status"] == "diverged" for r in rows), interrupted=interrupted,
                         wall_s=time.perf_counter() - t0, table=table)
    return report


def _counts(done: dict, specs: dict, running: int, queued: int, computed: int, elapsed: float) -> dict:
    rows = [done[k] for k in specs if k in done]
    rate = computed / elapsed if elapsed > 0 else 0.0
    left = len(specs) - len(rows)
    return {"done": len(rows), "failed": sum(r["status"] == "failed" for r in rows),
            "diverged": sum(r["status"] == "diverged" for r in rows), "running": running, "queued": queued,
            "left": left,
            "total": len(specs), "rate": rate, "eta_s": left / rate if rate > 0 else float("inf")}


def _finished(out: Path) -> dict[str, dict]:
    """The finished cells under ``out/cells``: {key: row} (a file that cannot be read is not finished)."""
    done = {}
    for path in sorted((Path(out) / "cells").glob("*.json")):
        try:
            done[path.stem] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
    return done


def _replace(path: Path, write: Callable[[Path], object]) -> None:
    """Write ``path`` whole or not at all: ``write`` fills a temporary file beside it, then renamed."""
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _write_cell(out: Path, key: str, row: dict) -> None:
    """One finished cell's row, as ``out/cells/KEY.json``."""
    text = json.dumps(row, default=_json_default, allow_nan=True)
    _replace(Path(out) / "cells" / f"{key}.json", lambda p: p.write_text(text))


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def write_table(study: Study, out: Path, specs: dict[str, tuple[Cell, dict]], done: dict[str, dict]) -> Path | None:
    """results.parquet and results.csv from the finished cells of ``study`` (module docstring), in the
    study's cell order; None when no cell has finished.
    """
    import pandas as pd

    records = []
    for key, (cell, _) in specs.items():
        if key not in done:
            continue
        row: dict[str, Any] = {"controller": cell.controller}
        for name, value in cell.values.items():
            row[name] = value if np.ndim(value) == 0 else json.dumps(value)
        row.update({"sample": cell.sample, "seed": cell.seed, "key": key})
        result = dict(done[key])
        row["status"], row["message"] = result.pop("status"), result.pop("message", "")
        row.update(result)
        records.append(row)
    if not records:
        return None
    table = pd.DataFrame.from_records(records)
    front = [*FIRST_COLUMNS, *study.swept, *CELL_COLUMNS]
    table = table[front + [c for c in table.columns if c not in front]]
    parquet = Path(out) / "results.parquet"
    _replace(parquet, lambda p: table.to_parquet(p, index=False))
    _replace(Path(out) / "results.csv", lambda p: table.to_csv(p, index=False))
    return parquet


def write_study(study: Study, out: Path, cells: int) -> None:
    """study.json: the study as read, its cell count and the versions of what it runs on."""
    versions: dict[str, str | None] = {}
    for module in ("lexmpc", "numpy", "scipy", "cvxpy", "osqp", "clarabel", "daqp", "casadi", "pinocchio", "dask",
                   "distributed", "pandas", "pyarrow"):
        try:
            versions[module] = str(__import__(module).__version__)
        except Exception:
            versions[module] = None
    info = {"study": study.source, "name": study.name, "cells": cells, "controllers": study.controllers,
            "grid_points": study.points, "samples": study.samples, "swept": study.swept,
            "python": sys.version.split()[0], "platform": platform.platform(), "versions": versions,
            "written": datetime.now(UTC).isoformat(timespec="seconds")}
    text = json.dumps(info, indent=2, default=str) + "\n"
    _replace(Path(out) / "study.json", lambda p: p.write_text(text))


def _short(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value)


class ProgressLine:
    """Cells done / failed / running, rate and ETA on stderr: redrawn in place on a terminal, a line
    every 10 s otherwise.
    """

    def __init__(self, stream: Any = None, interval: float = 10.0):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval, self.last = interval, 0.0

    def __call__(self, c: dict) -> None:
        """Show the counts ``c`` of :func:`sweep`'s progress callback."""
        now = time.monotonic()
        final = c["left"] == 0
        if not self.tty and not final and now - self.last < self.interval:
            return
        self.last = now
        eta = "?" if not np.isfinite(c["eta_s"]) else f"{c['eta_s']:.0f} s"
        text = (f"cells {c['done']}/{c['total']} (failed {c['failed']}, diverged {c['diverged']}), running "
                f"{c['running']}, queued {c['queued']}, {c['rate']:.2f} cells/s, ~{eta} left")
        if self.tty:
            self.stream.write("\r" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def summary_text(report: SweepReport, out: Path) -> str:
    """One paragraph of what the sweep did."""
    state = "interrupted" if report.interrupted else "done"
    return (f"sweep {state}: {report.cells} cells, {report.skipped} finished before, {report.computed} run now in "
            f"{report.wall_s:.1f} s; {report.failed} failed, {report.diverged} diverged -> "
            f"{report.table if report.table is not None else out}")

