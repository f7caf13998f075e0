"""Paper-style figures (figures 1-8 of the paper) of runs in memory or on disk.

The figure functions take runs, each a :class:`lexmpc.Log`, a :class:`lexmpc.runs.Run` or a run
directory (``lexmpc run`` writes them; lexmpc/runs.py), one or a list, and return a
:class:`matplotlib.figure.Figure`, so several controllers are compared on one axis each:

    >>> from lexmpc import plotting
    >>> plotting.save_all(["runs/nominal", "runs/pd"], "figs")     # task_<name>.png and inputs.png
    >>> fig = plotting.task_figure(log, "ee")                      # a Log straight from simulate

matplotlib is imported only when a figure is drawn (``pip install 'lexmpc[plot]'``); without a
display the "Agg" backend is selected. The figures are pyplot figures: close the ones you keep
(``matplotlib.pyplot.close(fig)``); :func:`save_all` closes its own.
"""

from __future__ import annotations

import os
import re
import sys
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import LexMPCError, UnknownNameError
from .runs import Run, load_run
from .simulation import Log

#: what the figure functions take: a run in memory or on disk, or a list of them
Runs = Log | Run | str | os.PathLike | Sequence[Log | Run | str | os.PathLike]


# ----- figures ------------------------------------------------------------------------------------
def _has_display() -> bool:
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def pyplot() -> Any:
    """matplotlib.pyplot, imported on first use; the "Agg" backend when there is no display."""
    try:
        import matplotlib
        if "matplotlib.pyplot" not in sys.modules and not _has_display():
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise LexMPCError(f"figures need matplotlib ({exc}); install it with: pip install 'lexmpc[plot]'") from None
    return plt


def _as_run(run: Log | Run | str | os.PathLike) -> Run:
    if isinstance(run, Run):
        return run
    if isinstance(run, Log):
        return Run.from_log(run)
    return load_run(run)


def _as_runs(runs: Runs) -> list[Run]:
    if isinstance(runs, (Log, Run, str, os.PathLike)):
        runs = [runs]
    out = [_as_run(r) for r in runs]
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


def _task_labels(runs: list[Run], task: str, m: int, labels: dict | None) -> list[str]:
    table = {**_labels_of(runs).get("tasks", {}), **(labels or {})}
    given = list(table.get(task, []))
    return [given[k] if k < len(given) else f"{task}[{k}]" for k in range(m)]


def _finish(fig: Any, axes: Any, title: str) -> Any:
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.margins(x=0)
    axes[0].legend(loc="best", fontsize="small", framealpha=0.85)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def task_figure(runs: Runs, task: str, labels: dict[str, list[str]] | None = None,
                title: str | None = None) -> Any:
    """Y of ``task`` against time for every run, one subplot per component, set-point dashed.

    Each run gets one colour and the legend names its controller. The set-point y_d is drawn once,
    black dashed, from the longest run (a run whose set-points differ gets its own dashed line in
    its colour).

    Args:
        runs: logs, runs or run directories (one or a list).
        task: the task's name.
        labels: task name -> component labels with units (``{"ee": ["x_ee [m]", "y_ee [m]"]}``);
            tasks it leaves out keep the labels the runs' problem recorded, else ``TASK[K]``.
        title: the figure's title (default: the problem's title of the task).

    Returns:
        The Figure.
    """
    runs = _as_runs(runs)
    have = [r for r in runs if task in r.y]
    if not have:
        raise UnknownNameError("task", task, {name for r in runs for name in r.tasks})
    m = max(r.dim(task) for r in have)
    names = dict(zip(map(id, runs), _legend_names(runs)))
    plt = pyplot()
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


def inputs_figure(runs: Runs, input_labels: list[str] | None = None, title: str = "Control inputs") -> Any:
    """U against time for every run, one subplot per input (the paper's figures 4 and 8).

    Finite input bounds found in a run's ``parameters.u_max`` are drawn dotted in the run's colour.

    Args:
        runs: logs, runs or run directories (one or a list).
        input_labels: names of the inputs (default: the known names of the runs' problem, else u0..).
        title: the figure's title.

    Returns:
        The Figure.
    """
    runs = _as_runs(runs)
    n = max(r.u.shape[1] for r in runs)
    if n == 0:
        raise LexMPCError("the runs have no input columns u0..")
    given = list(input_labels) if input_labels is not None else _labels_of(runs).get("inputs", [])
    labs = [given[j] if j < len(given) else f"u{j}" for j in range(n)]
    plt = pyplot()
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


def _input_bound(run: Run, n: int) -> np.ndarray | None:
    """|u| bounds from summary.parameters.u_max when present and well formed, else None."""
    value = (run.summary.get("parameters") or {}).get("u_max")
    try:
        arr = np.broadcast_to(np.asarray(value, dtype=float), (n,))
    except (TypeError, ValueError):
        return None
    return arr if np.any(np.isfinite(arr)) else None


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name)


def save_all(run_dirs: Runs, figdir: str | os.PathLike, labels: dict[str, list[str]] | None = None,
             input_labels: list[str] | None = None, dpi: int = 120) -> list[Path]:
    """Write ``task_<name>.png`` for every task of the runs and ``inputs.png`` into ``figdir``.

    Args:
        run_dirs: logs, runs or run directories (one or a list).
        figdir: the folder of the PNG files (created).
        labels: see :func:`task_figure`.
        input_labels: see :func:`inputs_figure`.
        dpi: resolution.

    Returns:
        The paths written, tasks in priority order (the CSV header's) and then the inputs.
    """
    runs = _as_runs(run_dirs)
    out_dir = Path(figdir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = list(dict.fromkeys(name for r in runs for name in r.tasks))
    plt = pyplot()
    written = []
    figures: list[tuple[str, Callable[[], Any]]] = [
        (f"task_{_safe(task)}.png", partial(task_figure, runs, task, labels=labels)) for task in tasks]
    figures.append(("inputs.png", partial(inputs_figure, runs, input_labels=input_labels)))
    for fname, make in figures:
        fig = make()
        try:
            fig.savefig(out_dir / fname, dpi=dpi, bbox_inches="tight")
        finally:
            plt.close(fig)
        written.append(out_dir / fname)
    return written
