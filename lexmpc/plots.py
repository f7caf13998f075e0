"""Paper-style figures (figures 1-8 of the paper) built from run directories.

A run directory holds ``trajectory.csv`` and ``summary.json`` as written by the ``lexmpc`` command:

    trajectory.csv   t, q0..q{n-1}, dq0..dq{n-1}, u0..u{n-1}, then per task y.TASK.K and yd.TASK.K
                     (K = 0..m-1), then V.TASK per task, then step_time; any other column is kept
                     in ``Run.extra`` and otherwise ignored
    summary.json     problem, controller, parameters, metrics {J, iae, effort, max_abs_u},
                     timing {median_s, p95_s, max_s}, failures, fallbacks

Task names and dimensions are read from the CSV header. :func:`load_run` turns a directory into a
:class:`Run`; the figure functions take runs (or directories) and return a
:class:`matplotlib.figure.Figure`, so several controllers can be compared on one axis each:

    >>> from lexmpc import plots
    >>> plots.save_all(["runs/nominal", "runs/pd"], "figs")     # task_<name>.png and inputs.png

matplotlib is imported only when a figure is drawn (``pip install 'lexmpc[plot]'``); without a
display the "Agg" backend is selected. The figures are pyplot figures: close the ones you keep
(``matplotlib.pyplot.close(fig)``); :func:`save_all` closes its own.
"""
from __future__ import annotations

import csv
import json
import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import LexMPCError, UnknownNameError

_INDEXED = re.compile(r"^(q|dq|u)(\d+)$")
_TASK_COL = re.compile(r"^(y|yd)\.(.+)\.(\d+)$")


@dataclass
class Run:
    """One closed-loop run read back from its directory; arrays are indexed by control step k.

    ``q``, ``dq``, ``u`` have shape (N, n); ``y[task]`` and ``yd[task]`` (N, m_task); ``V[task]`` and
    ``step_time`` (N,) (``None`` when the column is absent). ``tasks`` keeps the order of the CSV
    header (the priority order). ``extra`` holds the unknown columns (floats where they parse,
    strings otherwise); ``summary`` is the parsed ``summary.json`` (empty if the file is missing).
    """

    path: Path
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    u: np.ndarray
    y: dict[str, np.ndarray]
    yd: dict[str, np.ndarray]
    V: dict[str, np.ndarray]
    step_time: np.ndarray | None
    summary: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    @property
    def tasks(self) -> list[str]:
        return list(self.y)

    @property
    def controller(self) -> str:
        """The controller's name from summary.json, else the directory name."""
        return str(self.summary.get("controller") or self.path.name)

    @property
    def problem(self) -> str | None:
        return self.summary.get("problem")

    def dim(self, task: str) -> int:
        return self.y[task].shape[1]


def _column_matrix(cols: dict, prefix: str, where: Path) -> np.ndarray:
    """Stack the columns prefix0, prefix1, ... (checked to be contiguous) into an (N, n) array."""
    idx = sorted(int(m.group(2)) for name in cols if (m := _INDEXED.match(name)) and m.group(1) == prefix)
    if idx != list(range(len(idx))):
        raise LexMPCError(f"{where}: columns {prefix}0..{prefix}{len(idx) - 1} expected, found indices {idx}")
    n_rows = len(cols["t"])
    return np.column_stack([cols[f"{prefix}{k}"] for k in idx]) if idx else np.empty((n_rows, 0))


def _as_float(values: list[str]):
    """A float array if every cell parses (empty cells are NaN), else None."""
    try:
        return np.array([float(v) if v.strip() else np.nan for v in values])
    except ValueError:
        return None


def load_run(directory) -> Run:
    """Read ``directory/trajectory.csv`` and ``directory/summary.json`` into a :class:`Run`.

    The CSV is required; a missing summary.json gives an empty ``summary`` (the legend then uses the
    directory name). Raises :class:`LexMPCError` naming the file for anything unreadable.
    """
    path = Path(directory)
    csv_path = path / "trajectory.csv"
    if not csv_path.is_file():
        raise LexMPCError(f"{path}: not a run directory (no trajectory.csv)")
    with open(csv_path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise LexMPCError(f"{csv_path}: empty file (a header row is expected)")
    header, body = [h.strip() for h in rows[0]], [r for r in rows[1:] if r]
    if len(set(header)) != len(header):
        raise LexMPCError(f"{csv_path}: duplicate column names in the header")
    if "t" not in header:
        raise LexMPCError(f"{csv_path}: no column 't' in the header {header[:6]}...")
    bad = [i + 2 for i, r in enumerate(body) if len(r) != len(header)]
    if bad:
        raise LexMPCError(f"{csv_path}: row(s) {bad[:5]} do not have {len(header)} cells")
    raw = {name: [r[i] for r in body] for i, name in enumerate(header)}

    numeric, extra = {}, {}
    for name, values in raw.items():
        arr = _as_float(values)
        known = name in ("t", "step_time") or _INDEXED.match(name) or _TASK_COL.match(name) or name.startswith("V.")
        if arr is None:
            if known:
                raise LexMPCError(f"{csv_path}: column {name!r} holds non-numeric values")
            extra[name] = values
        elif known:
            numeric[name] = arr
        else:
            extra[name] = arr

    # tasks and their dimensions, in the order of the header
    comps: dict[str, dict[str, list[int]]] = {}
    for name in header:
        m = _TASK_COL.match(name)
        if m:
            comps.setdefault(m.group(2), {"y": [], "yd": []})[m.group(1)].append(int(m.group(3)))
    y, yd, V = {}, {}, {}
    for task, kinds in comps.items():
        for kind in ("y", "yd"):
            if sorted(kinds[kind]) != list(range(len(kinds[kind]))) or not kinds[kind]:
                raise LexMPCError(f"{csv_path}: task {task!r}: columns {kind}.{task}.0.. are missing or not contiguous")
        if len(kinds["y"]) != len(kinds["yd"]):
            raise LexMPCError(f"{csv_path}: task {task!r} has {len(kinds['y'])} y columns but {len(kinds['yd'])} yd columns")
        m = len(kinds["y"])
        y[task] = np.column_stack([numeric[f"y.{task}.{k}"] for k in range(m)])
        yd[task] = np.column_stack([numeric[f"yd.{task}.{k}"] for k in range(m)])
        if f"V.{task}" in numeric:
            V[task] = numeric[f"V.{task}"]

    summary: dict = {}
    js = path / "summary.json"
    if js.is_file():
        try:
            summary = json.loads(js.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise LexMPCError(f"{js}: not valid JSON ({exc})") from None
        if not isinstance(summary, dict):
            raise LexMPCError(f"{js}: expected a JSON object at the top level")
    return Run(path=path, t=numeric["t"], q=_column_matrix(numeric, "q", csv_path),
               dq=_column_matrix(numeric, "dq", csv_path), u=_column_matrix(numeric, "u", csv_path),
               y=y, yd=yd, V=V, step_time=numeric.get("step_time"), summary=summary, extra=extra)


# ----- figures ------------------------------------------------------------------------------------
def _has_display() -> bool:
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _pyplot():
    """matplotlib.pyplot, imported on first use; "Agg" when there is no display."""
    try:
        import matplotlib
        if "matplotlib.pyplot" not in sys.modules and not _has_display():
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise LexMPCError(f"figures need matplotlib ({exc}); install it with: pip install 'lexmpc[plot]'") from None
    return plt


def _as_runs(runs) -> list[Run]:
    if isinstance(runs, (Run, str, os.PathLike)):
        runs = [runs]
    out = [r if isinstance(r, Run) else load_run(r) for r in runs]
    if not out:
        raise LexMPCError("no runs to plot")
    return out


def _legend_names(runs: list[Run]) -> list[str]:
    """Controller names; a name used by several runs gets its directory name appended."""
    names = [r.controller for r in runs]
    return [f"{n} ({r.path.name})" if names.count(n) > 1 else n for n, r in zip(names, runs)]


def _labels_of(runs: list[Run]) -> dict:
    """The labels a problem plugin recorded in summary.json: {"tasks": {task: [..]}, "titles": {..}, "inputs": [..]}."""
    return runs[0].summary.get("labels", {}) if runs else {}


def _task_labels(runs, task: str, m: int, labels) -> list[str]:
    table = {**_labels_of(runs).get("tasks", {}), **(labels or {})}
    given = list(table.get(task, []))
    return [given[k] if k < len(given) else f"{task}[{k}]" for k in range(m)]


def _finish(fig, axes, title: str):
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.margins(x=0)
    axes[0].legend(loc="best", fontsize="small", framealpha=0.85)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def task_figure(runs, task: str, labels: dict[str, list[str]] | None = None, title: str | None = None):
    """y of ``task`` against time for every run, one subplot per component, set-point dashed.

    ``runs`` are :class:`Run` objects or run directories (one or a list); each run gets one colour
    and the legend names its controller. The set-point y_d is drawn once, black dashed, from the
    longest run (a run whose set-points differ gets its own dashed line in its colour).
    ``labels`` maps task name to component labels with units (for example
    ``{"ee": ["x_ee [m]", "y_ee [m]"]}``); tasks it leaves out keep the known labels of the runs'
    problem (recorded by its plugin in summary.json), else ``TASK[K]``. Returns the Figure.
    """
    runs = _as_runs(runs)
    have = [r for r in runs if task in r.y]
    if not have:
        raise UnknownNameError("task", task, {name for r in runs for name in r.tasks})
    m = max(r.dim(task) for r in have)
    names = dict(zip(map(id, runs), _legend_names(runs)))
    plt = _pyplot()
    fig, axes = plt.subplots(m, 1, sharex=True, figsize=(8.0, 1.0 + 2.6 * m), squeeze=False)
    axes = axes[:, 0]
    comp = _task_labels(runs, task, m, labels)
    for i, r in enumerate(runs):
        if task not in r.y:
            continue
        for k in range(r.dim(task)):
            axes[k].plot(r.t, r.y[task][:, k], color=f"C{i}", lw=1.5, label=names[id(r)])
    ref = max(have, key=lambda r: len(r.t))
    for k in range(ref.dim(task)):
        axes[k].plot(ref.t, ref.yd[task][:, k], "k--", lw=1.1, label="set-point $y_d$")
    for i, r in enumerate(runs):         # a run with other set-points gets its own dashed line
        if task in r.y and not _same_setpoint(r, ref, task):
            for k in range(r.dim(task)):
                axes[k].plot(r.t, r.yd[task][:, k], "--", color=f"C{i}", lw=1.0,
                             label=f"$y_d$ of {names[id(r)]}")
    for ax, lab in zip(axes, comp):
        ax.set_ylabel(lab)
    if title is None:
        title = _labels_of(runs).get("titles", {}).get(task, f"Task {task}")
    return _finish(fig, axes, title)


def _same_setpoint(run: Run, ref: Run, task: str) -> bool:
    """True when ``run`` has the set-point of ``ref`` at the samples they share."""
    if run is ref:
        return True
    k = min(len(run.t), len(ref.t))
    a, b = run.yd[task][:k], ref.yd[task][:k]
    return a.shape == b.shape and np.allclose(run.t[:k], ref.t[:k]) and np.allclose(a, b, equal_nan=True)


def inputs_figure(runs, input_labels: list[str] | None = None, title: str = "Control inputs"):
    """u against time for every run, one subplot per input (the paper's figures 4 and 8).

    ``input_labels`` names the inputs (default: the known names of the runs' problem, else ``u0``..).
    Finite input bounds found in a run's ``parameters.u_max`` are drawn dotted in the run's colour.
    """
    runs = _as_runs(runs)
    n = max(r.u.shape[1] for r in runs)
    if n == 0:
        raise LexMPCError("the runs have no input columns u0..")
    given = list(input_labels) if input_labels is not None else _labels_of(runs).get("inputs", [])
    labs = [given[j] if j < len(given) else f"u{j}" for j in range(n)]
    plt = _pyplot()
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(8.0, 1.0 + 2.3 * n), squeeze=False)
    axes = axes[:, 0]
    for i, (r, name) in enumerate(zip(runs, _legend_names(runs))):
        bound = _input_bound(r, r.u.shape[1])
        for j in range(r.u.shape[1]):
            axes[j].plot(r.t, r.u[:, j], color=f"C{i}", lw=1.3, label=name)
            if bound is not None and np.isfinite(bound[j]) and len(r.t):
                axes[j].hlines([-bound[j], bound[j]], r.t[0], r.t[-1], colors=f"C{i}", linestyles=":", lw=1.0)
    for ax, lab in zip(axes, labs):
        ax.set_ylabel(lab)
    return _finish(fig, axes, title)


def _input_bound(run: Run, n: int):
    """|u| bounds from summary.parameters.u_max when present and well formed, else None."""
    value = (run.summary.get("parameters") or {}).get("u_max")
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    except (TypeError, ValueError):
        return None
    return arr if np.any(np.isfinite(arr)) else None


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name)


def save_all(run_dirs, figdir, labels: dict[str, list[str]] | None = None,
             input_labels: list[str] | None = None, dpi: int = 120) -> list[Path]:
    """Write ``task_<name>.png`` for every task of the runs and ``inputs.png`` into ``figdir``.

    Returns the paths written, tasks in priority order (the CSV header's) and then the inputs.
    """
    runs = _as_runs(run_dirs)
    out_dir = Path(figdir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = list(dict.fromkeys(name for r in runs for name in r.tasks))
    plt = _pyplot()
    written = []
    figures = [(f"task_{_safe(task)}.png", lambda task=task: task_figure(runs, task, labels=labels))
               for task in tasks]
    figures.append(("inputs.png", lambda: inputs_figure(runs, input_labels=input_labels)))
    for fname, make in figures:
        fig = make()
        try:
            fig.savefig(out_dir / fname, dpi=dpi, bbox_inches="tight")
        finally:
            plt.close(fig)
        written.append(out_dir / fname)
    return written
