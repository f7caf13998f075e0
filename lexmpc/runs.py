"""Run files: a run written to a directory and read back (the command line's output contract).

    trajectory.csv   t, q0..q{n-1}, dq0..dq{n-1}, u0..u{n-1}, then per task y.TASK.K and yd.TASK.K
                     (K = 0..m-1), then V.TASK per task, then step_time, then the extension columns
                     status (the statuses of the step's stages, joined by |) and fallback (the
                     fallback used, empty when none)
    summary.json     problem, controller, parameters (every value the run used, derived ones as numbers;
                     infinite entries as "inf" / "-inf", since JSON has no infinity), overridden, derived
                     (the keys the plugin derived), plant_parameters (what the simulator's
                     plant was built from: the parameters, with the plant.* overrides), plant_overridden,
                     controller_options (what was given), controller_settings (every argument the
                     controller was built with, defaults included), labels,
                     metrics {J, iae, effort, max_abs_u, time_to_halve}, timing {median_s, p95_s,
                     p99_s, max_s, first_s}, latency {the same keys: state to input, without the
                     rti mode's preparation}, prepared_levels, failures, fallbacks, deadline_hits, diverged,
                     interrupted, stop_reason, steps, iterations, solver_failures {total, filters,
                     level1, ...}, input_bounds {clipped_steps, max_excess}, controller_info (what
                     the controller computed with: the MPC's numerics "c" | "vm" | "numpy" and those of its nominal
                     rollout (nominal_numerics, nominal_reason), its QP path),
                     step_times {task: the times its set-point jumps}, u_bounds {u_min, u_max: the
                     model's input box, "inf" where unbounded} (what the figures mark)
    run.toml         the run file that repeats the run (lexmpc/problem/config.py):
                     ``lexmpc run --config DIR/run.toml --out OTHER``

:func:`write_run` writes both, into a temporary folder that then replaces ``out``, so a folder never
holds a mix of two runs; :func:`check_output` refuses, before a run, a folder that cannot be written
or that holds something already (unless told to overwrite). :func:`load_run` reads a run into a
:class:`Run` (any other column is kept in ``Run.extra``); :meth:`Run.from_log` gives the same view
of a run in memory.
"""

from __future__ import annotations

import csv
import inspect
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .controllers.base import BOUND_TOL
from .controllers.registry import CONTROLLERS
from .exceptions import LexMPCError, SpecError
from .limits.joint_limits import JointLimits
from .problem.config import RunConfig
from .problem.discovery import load_problem
from .problem.problem import Problem
from .simulation import Log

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
        """Task names in the order of the header (the priority order)."""
        return list(self.y)

    @property
    def controller(self) -> str:
        """The controller's name from summary.json, else the directory name."""
        return str(self.summary.get("controller") or self.path.name)

    @property
    def problem(self) -> str | None:
        """The problem's name from summary.json."""
        return self.summary.get("problem")

    def dim(self, task: str) -> int:
        """The dimension of ``task``."""
        return self.y[task].shape[1]

    @classmethod
    def from_log(cls, log: Log, summary: dict | None = None, path: Path | str | None = None) -> Run:
        """An in-memory run of a :class:`lexmpc.Log` (figures of a run not written to disk).

        Args:
            log: the log.
            summary: what summary.json would hold (labels, parameters), if known.
            path: a name for the run (default: the controller's name).

        Returns:
            The :class:`Run`.
        """
        n = log.nq
        return cls(path=Path(path or log.controller), t=log.t, q=log.x[:, :n], dq=log.x[:, n:], u=log.u,
                   y=dict(log.y), yd=dict(log.yd), V=dict(log.V), step_time=log.step_time,
                   summary={"problem": log.problem, "controller": log.controller, **(summary or {})})


def _column_matrix(cols: dict, prefix: str, where: Path) -> np.ndarray:
    """Stack the columns prefix0, prefix1, ... (checked to be contiguous) into an (N, n) array."""
    idx = sorted(int(m.group(2)) for name in cols if (m := _INDEXED.match(name)) and m.group(1) == prefix)
    if idx != list(range(len(idx))):
        raise LexMPCError(f"{where}: columns {prefix}0..{prefix}{len(idx) - 1} expected, found indices {idx}")
    n_rows = len(cols["t"])
    return np.column_stack([cols[f"{prefix}{k}"] for k in idx]) if idx else np.empty((n_rows, 0))


def _as_float(values: list[str]) -> np.ndarray | None:
    """A float array if every cell parses (empty cells are NaN), else None."""
    try:
        return np.array([float(v) if v.strip() else np.nan for v in values])
    except ValueError:
        return None


def load_run(directory: str | os.PathLike) -> Run:
    """Read ``directory/trajectory.csv`` and ``directory/summary.json`` into a :class:`Run`.

    The CSV is required; a missing summary.json gives an empty ``summary`` (the legend then uses the
    directory name). Raises :class:`LexMPCError` naming the file for anything unreadable.

    Args:
        directory: a run directory written by :func:`write_run` (``lexmpc run``).

    Returns:
        The :class:`Run`.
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

    numeric: dict[str, np.ndarray] = {}
    extra: dict = {}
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
    y: dict[str, np.ndarray] = {}
    yd: dict[str, np.ndarray] = {}
    V: dict[str, np.ndarray] = {}
    for task, kinds in comps.items():
        for kind in ("y", "yd"):
            if sorted(kinds[kind]) != list(range(len(kinds[kind]))) or not kinds[kind]:
                raise LexMPCError(f"{csv_path}: task {task!r}: columns {kind}.{task}.0.. are missing or not contiguous")
        if len(kinds["y"]) != len(kinds["yd"]):
            raise LexMPCError(f"{csv_path}: task {task!r} has {len(kinds['y'])} y columns but "
                              f"{len(kinds['yd'])} yd columns")
        dim = len(kinds["y"])
        y[task] = np.column_stack([numeric[f"y.{task}.{k}"] for k in range(dim)])
        yd[task] = np.column_stack([numeric[f"yd.{task}.{k}"] for k in range(dim)])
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


def from_json(value: object) -> object:
    """A summary.json value with the texts "inf", "-inf" and "nan" (JSON has no such numbers) as floats."""
    if isinstance(value, list):
        return [from_json(v) for v in value]
    if isinstance(value, str) and value in ("inf", "-inf", "nan"):
        return float(value)
    return value


def rebuild(run: Run) -> Problem:
    """The run's problem built again from summary.json, its plant/model mismatch included.

    Every recorded value is given, not only the overridden ones, so a plugin whose defaults changed
    since builds the problem the run had, except the derived ones (``derived``), which are derived
    again as they were; values recorded as None are derived again too.

    Args:
        run: a run read by :func:`load_run` (its summary names the problem).

    Returns:
        The :class:`lexmpc.Problem`.

    Raises:
        SpecError: the summary names no problem, or its values are refused now.
    """
    s = run.summary
    if not run.problem:
        raise SpecError("summary.json", f"{run.path}: no problem named; give a run folder written by 'lexmpc run'")
    params = s.get("parameters") or {}
    derived = set(s.get("derived") or [])
    overrides: dict = {k: from_json(v) for k, v in params.items() if v is not None and k not in derived}
    plant = s.get("plant_parameters") or {}
    for key in s.get("plant_overridden") or []:
        name = key.removeprefix("plant.")
        if name in plant:
            overrides[key] = from_json(plant[name])
    return load_problem(str(run.problem), overrides)


def timing(step_time: np.ndarray) -> dict:
    """Median and tails of the per-step wall time, excluding the first call (set-up, compilation)."""
    s = np.asarray(step_time[1:] if len(step_time) > 1 else step_time, dtype=float)
    if s.size == 0:
        return {"median_s": None, "p95_s": None, "p99_s": None, "max_s": None, "first_s": None}
    return {"median_s": float(np.median(s)), "p95_s": float(np.percentile(s, 95)),
            "p99_s": float(np.percentile(s, 99)), "max_s": float(np.max(s)),
            "first_s": float(step_time[0])}


def iteration_stats(iterations: list[list[int]]) -> dict:
    """Median and max of the iterations of each solved stage (SQP iterations per MPC level)."""
    out = {}
    depth = max((len(it) for it in iterations), default=0)
    for p in range(depth):
        vals = [it[p] for it in iterations if len(it) > p]
        out[f"level{p + 1}"] = {"median": float(np.median(vals)), "max": int(np.max(vals)), "steps": len(vals)}
    return out


def solver_failures(log: Log) -> dict:
    """Failed QP solves of a run: in all, per level (every SQP iteration's), and of the safety filters."""
    out = {"total": int(sum(r.solver_failures for r in log.results))}
    depth = max((len(r.levels) for r in log.results), default=0)
    for p in range(depth):
        out[f"level{p + 1}"] = int(sum(r.levels[p].qp_failures for r in log.results if len(r.levels) > p))
    out["filters"] = out["total"] - sum(v for k, v in out.items() if k.startswith("level"))
    return out


def input_bounds(log: Log) -> dict:
    """How far the controller's inputs went past the bounds before they were clipped to them."""
    excess = [r.bound_excess for r in log.results]
    return {"clipped_steps": int(sum(e > BOUND_TOL for e in excess)), "max_excess": float(max(excess, default=0.0))}


def controller_settings(problem: Problem, name: str, options: dict | None = None) -> dict:
    """Every argument controller ``name`` is built with on ``problem``, with the value it takes: the
    caller's, the problem's (:meth:`lexmpc.Problem.controller_options`), else the constructor's default.

    Joint limits are given as their bounds ({"q_min", "q_max", "dq_max"}) or None; a value that is not
    a number, a text, a list or a table is given as its text.
    """
    if name not in CONTROLLERS:
        return {}
    merged = problem.controller_options(name, **(options or {}))
    out: dict = {}
    for arg, spec in inspect.signature(CONTROLLERS[name].load().__init__).parameters.items():
        if arg in ("self", "system", "hierarchy") or spec.kind in (spec.VAR_POSITIONAL, spec.VAR_KEYWORD):
            continue
        value = merged.get(arg, spec.default)
        out[arg] = None if value is inspect.Parameter.empty else _setting(value)
    return out


def _setting(value: object) -> object:
    """A controller argument as JSON: numbers, texts, lists, tables; joint limits as their bounds."""
    if isinstance(value, JointLimits):
        return {"q_min": value.q_min.tolist(), "q_max": value.q_max.tolist(), "dq_max": value.dq_max.tolist()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _setting(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_setting(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def summarize(problem: Problem, log: Log, controller_options: dict | None = None) -> dict:
    """The summary of a run: what was run, with which parameters, and what it achieved."""
    p = problem.params
    settings = controller_settings(problem, log.controller, controller_options)
    info = log.controller_info
    for key, resolved in (("solver", "qp_solver"), ("sqp_iterations", "sqp_iterations"), ("sqp_tol", "sqp_tol"),
                          ("sqp_backtracks", "sqp_backtracks"), ("condensed", "condensed")):
        if key in settings and settings[key] is None and resolved in info:    # None: "the mode's": say which
            settings[key] = info[resolved]
    if settings.get("compiled") is None and "numerics" in info:
        settings["compiled"] = info["numerics"] != "numpy"
    if settings.get("compiled_sqp") is None and "level_sqp" in info:
        settings["compiled_sqp"] = info["level_sqp"] == "c"
    return {"problem": problem.name, "controller": log.controller,
            "parameters": _json_safe(p.as_dict()), "overridden": list(p.overridden),
            "derived": list(p.derived),
            "plant_parameters": _json_safe(problem.plant_params.as_dict()),
            "plant_overridden": [f"plant.{k}" for k in problem.plant_keys],
            "controller_options": dict(controller_options or {}),
            "controller_settings": _json_safe(settings),
            "labels": problem.labels,
            "metrics": log.metrics(p.get("phi", 0.1)), "timing": timing(log.step_time),
            "latency": timing(log.latency), "prepared_levels": int(log.prepared_levels),
            "failures": int(log.failures), "fallbacks": int(log.fallbacks),
            "deadline_hits": int(log.deadline_hits), "rate_conflicts": int(log.rate_conflicts),
            "diverged": bool(log.diverged), "interrupted": bool(log.interrupted), "stop_reason": log.stop_reason,
            "steps": int(len(log.t)), "iterations": iteration_stats(log.iterations),
            "solver_failures": solver_failures(log), "input_bounds": input_bounds(log),
            "controller_info": dict(log.controller_info),
            "step_times": {k: [float(t) for t in v] for k, v in log.step_times.items()},
            "u_bounds": dict(zip(("u_min", "u_max"), (b.tolist() for b in problem.system.input_bounds())))}


def _json_safe(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)           # JSON has no inf/nan: "inf" keeps the meaning readable
    return obj


def check_output(out: str | os.PathLike, overwrite: bool = False, field: str = "--out") -> Path:
    """Refuse, before a run, an output folder that cannot be written, or one that holds something.

    Args:
        out: the run folder.
        overwrite: a folder that holds files may be replaced.
        field: its name in error messages.

    Returns:
        The folder as a Path (its parent created).
    """
    out = Path(out)
    for folder in [out, *out.parents]:
        if folder.exists() and not folder.is_dir():
            raise SpecError(field, f"{out} cannot be a folder: {folder} is a file")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise SpecError(field, f"{out} holds files already; choose another folder or pass --overwrite to replace it")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent)
        os.rmdir(probe)
    except OSError as exc:
        raise SpecError(field, f"{out} cannot be written ({exc.strerror or exc})") from None
    return out


RUN_TOML_HEADER = "# what this run was given; repeat it with: lexmpc run --config run.toml --out OTHER_FOLDER\n"


def run_config(problem: Problem, controller: str, controller_options: dict | None = None) -> RunConfig:
    """The run file (``run.toml``) that repeats a run: the problem, the controller, the parameters
    given (the plant's as ``plant.KEY``) and the controller's options that a run file can hold
    (numbers, texts, booleans; others are left out: a Python caller's objects).
    """
    p = problem.params
    parameters = {key: p[key] for key in p.overridden}
    parameters.update({f"plant.{key}": problem.plant_params[key] for key in problem.plant_keys})
    options = {key: value for key, value in (controller_options or {}).items() if _in_toml(value)}
    return RunConfig(problem=problem.name, controller=controller, parameters=parameters, options=options)


def _in_toml(value: object) -> bool:
    """Whether a run file can hold an option: a number, a text, a boolean, or a list of them."""
    if isinstance(value, (list, tuple)):
        return all(_in_toml(v) for v in value)
    return isinstance(value, (bool, int, float, str)) and not isinstance(value, np.generic)


def write_run(problem: Problem, log: Log, out: str | os.PathLike, controller_options: dict | None = None) -> dict:
    """Write ``out/trajectory.csv`` and ``out/summary.json``; a folder already there is replaced.

    The files are written into a temporary folder beside ``out`` that then takes its place, so a
    folder never holds a mix of two runs, and an interrupted write leaves the old run as it was.

    Args:
        problem: the problem the run was of (its parameters and labels go into the summary).
        log: the run.
        out: the run directory.
        controller_options: the options the controller was built with (recorded).

    Returns:
        The summary.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    summary = summarize(problem, log, controller_options)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        header, data = log.columns()
        with open(tmp / "trajectory.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(header + ["status", "fallback"])
            for row, st, fb in zip(data, log.status, log.fallback):
                w.writerow([f"{v:.10g}" for v in row] + ["|".join(s.value for s in st), "" if fb is None else str(fb)])
        (tmp / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2) + "\n")
        config = run_config(problem, log.controller, controller_options)
        (tmp / "run.toml").write_text(RUN_TOML_HEADER + config.to_toml())
        os.chmod(tmp, 0o755)
        old = None
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            out.rename(old)
        tmp.rename(out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return summary


def run_and_write(problem_name: str, controller: str, overrides: Sequence[str] | None, out: str | os.PathLike,
                  duration: float | None = None, quiet: bool = False, options: dict | None = None,
                  overwrite: bool = True, progress: bool | str | None = None) -> dict:
    """Build a problem and a controller, simulate, and write the run (what ``lexmpc run`` does).

    Everything is checked before the simulation starts: the parameters, the controller's options,
    and the output folder.

    Args:
        problem_name: the plugin.
        controller: the controller's name.
        overrides: ``KEY=VALUE`` parameter overrides.
        out: the run directory.
        duration: seconds (recorded as the parameter ``duration``).
        quiet: no progress line (the same as ``progress="none"``).
        options: controller options.
        overwrite: an output folder that holds files may be replaced.
        progress: see :func:`lexmpc.simulate`.

    Returns:
        The run's summary (``diverged`` and ``interrupted`` say whether it ended early).
    """
    overrides = list(overrides or [])
    if duration is not None:
        overrides.append(f"duration={duration!r}")      # recorded in summary.json with the rest
    problem = load_problem(problem_name, overrides)
    options = {**problem.controller_defaults.get(controller, {}), **(options or {})}
    ctrl = problem.controller(controller, **options)
    check_output(out, overwrite)
    log = problem.simulate(ctrl, progress="none" if quiet else progress)
    return write_run(problem, log, out, controller_options=options)


def summary_line(summary: dict, out: str | os.PathLike) -> str:
    """One line about a run: J, IAE per task, effort, peak input, step time, failures, fallbacks."""
    m, tm = summary["metrics"], summary["timing"]
    iae = ", ".join(f"{k} {v:.3f}" for k, v in m["iae"].items())
    ended = ""
    if summary.get("diverged") or summary.get("interrupted"):
        ended = f" [{'diverged' if summary.get('diverged') else 'interrupted'}: {summary.get('stop_reason', '')}]"
    median = tm["median_s"]
    return (f"{summary['problem']} / {summary['controller']}: J = {m['J']:.2f}, IAE: {iae}, "
            f"effort = {m['effort']:.1f}, max|u| = {max(m['max_abs_u'], default=float('nan')):.2f}, "
            f"step median {1e3 * median if median is not None else float('nan'):.3f} ms, "
            f"failures {summary['failures']}, fallbacks {summary['fallbacks']}, steps {summary['steps']}"
            f"{ended} -> {out}")
