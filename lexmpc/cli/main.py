"""The ``lexmpc`` command.

    lexmpc problems [PROBLEM]                      list problems (or one problem's parameters)
    lexmpc run PROBLEM --controller NAME [--duration S] [--out DIR] [--set KEY=VALUE ...]
    lexmpc plot DIR [DIR ...] --out FIGDIR         paper-style figures of runs
    lexmpc paper [--out DIR]                       the paper's case study, every controller, figures
    lexmpc bench [--duration S] [--modes ...]      MPC modes' compute time against CasADi + IPOPT
    lexmpc sweep STUDY.toml --out DIR [--workers N | --scheduler ADDRESS] [--dry-run] [--keep-runs]
                                                   a study's runs on Dask, resumable (docs/sweeps.md)
    lexmpc sweep-plot DIR [--metric J]             a study's figures
    lexmpc animate DIR --out FILE.html|.gif|.mp4   an animation of a run

Exit status: 0 done; 2 bad input (the message names the field and what is allowed; nothing has
run); 3 the run diverged (the partial run is written, "diverged": true); 130 interrupted by SIGINT or
SIGTERM (the partial run is written, "interrupted": true); 1 an error of lexmpc's own.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import re
import sys
from collections.abc import Sequence
from importlib import metadata
from pathlib import Path
from typing import NoReturn

from ..controllers.mpc.modes import MODES as MPC_MODES
from ..controllers.mpc.modes import SUMMARIES as MODE_SUMMARIES
from ..controllers.registry import CONTROLLERS, POINTWISE_REFERENCES
from ..exceptions import LexMPCError, SpecError, UnknownNameError, did_you_mean
from ..problem.config import RunConfig
from ..problem.discovery import plugins
from ..problem.parameters import parse_value, split_override
from ..progress import MODES as PROGRESS_MODES
from ..runs import check_output, run_and_write, summary_line
from ..validation import positive, whole_number
from .animate import add_parser as add_animate_parser
from .animate import cmd_animate

USAGE_ERROR = 2
DIVERGED = 3
INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse with a suggestion for a mistyped choice (``lexmpc rn`` -> did you mean 'run'?)."""

    def error(self, message: str) -> NoReturn:
        match = _INVALID_CHOICE.search(message)
        if match:
            choices = [c.strip().strip("'") for c in match.group(2).split(",")]
            message += did_you_mean(match.group(1), choices)
        super().error(message)


_INVALID_CHOICE = re.compile(r"invalid choice: '([^']*)' \(choose from (.*)\)")


def _parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="lexmpc", description="Strict task-priority control with CLFs and lexicographic MPC.")
    ap.add_argument("--version", action="version", version=f"lexmpc {version()}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("problems", help="list the problem plugins, or one problem's parameters")
    p.add_argument("problem", nargs="?", help="show this problem's parameters and defaults")

    r = sub.add_parser("run", help="run one controller on one problem")
    r.add_argument("problem", nargs="?", help="the problem (lexmpc problems lists them; or 'problem' in --config)")
    r.add_argument("--controller", choices=list(CONTROLLERS),
                   help="; ".join(f"{name}: {entry.summary}" for name, entry in CONTROLLERS.items())
                   + " (or 'controller' in --config)")
    r.add_argument("--config", type=Path, metavar="RUN.toml",
                   help="a run file: the problem, controller, duration, [parameters] (what --set holds) and "
                        "[options]; every run folder holds one (run.toml) that repeats it; the command line wins")
    r.add_argument("--duration", type=float, help="seconds to simulate (default: the scenario's)")
    r.add_argument("--out", type=Path, help="output directory (default: runs/PROBLEM-CONTROLLER)")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter, e.g. --set m0=3 --set 'q0=[0, pi/4, pi/2]' (repeatable)")
    r.add_argument("--overwrite", action="store_true", help="replace what the output folder holds")
    _progress_options(r)
    _controller_options(r)

    pl = sub.add_parser("plot", help="draw paper-style figures of one or more run directories")
    pl.add_argument("runs", nargs="+", type=Path)
    pl.add_argument("--out", type=Path, required=True, help="directory for the PNG files")

    pa = sub.add_parser("paper", help="reproduce the paper's case study with every controller, with figures")
    pa.add_argument("--out", type=Path, default=Path("runs/paper"))
    pa.add_argument("--duration", type=float, help="seconds to simulate (default 50)")
    pa.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    pa.add_argument("--config", type=Path, metavar="RUN.toml", help="a run file whose [parameters] apply to every run")
    pa.add_argument("--workers", type=int, help="runs at once, each in its own process (default: the cores; "
                                                "1: one after the other, with progress bars)")
    _progress_options(pa)
    b = sub.add_parser("bench", help="per-step compute time of the MPC modes against a general NLP solver")
    b.add_argument("--duration", type=float, default=4.0, help="closed-loop seconds per mode (default 4)")
    b.add_argument("--modes", default="realtime,converged", help="comma-separated MPC modes")
    b.add_argument("--no-reference", action="store_true", help="skip the CasADi + IPOPT reference")
    b.add_argument("--no-growth", action="store_true", help="skip the growth table over N and levels")
    b.add_argument("--growth-duration", type=float, default=1.0, help="closed-loop seconds per growth point")
    b.add_argument("--every", type=int, default=5, help="reference: every k-th state of the closed loop")
    b.add_argument("--no-parts", action="store_true", help="skip the profile of a realtime step's parts")
    b.add_argument("--panda-duration", type=float, default=5.0,
                   help="closed-loop seconds of the Panda in the realtime mode (0: skip)")
    b.add_argument("--scenarios", type=int, default=0,
                   help="the realtime mode against converged over this many closed loops (0: skip; docs/realtime.md)")
    b.add_argument("--scenario-duration", type=float, default=10.0, help="seconds of each of those closed loops")
    b.add_argument("--members", type=int, default=1,
                   help="closed loops per scenario: its own initial state and copies moved by 1e-9, which "
                        "measure the loops' own chaos (default 1: none)")
    b.add_argument("--short", action="store_true", help="a quick run that proves the benchmark works (CI)")
    b.add_argument("--out", type=Path, default=Path("runs/bench.json"), help="JSON of every figure")

    sw = sub.add_parser("sweep", help="a study: many runs (controllers x grid x Monte-Carlo samples) on Dask")
    sw.add_argument("study", type=Path, help="the study file (TOML; docs/sweeps.md)")
    sw.add_argument("--out", type=Path, required=True, help="the study's folder (results.parquet, results.csv, ...)")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="processes of the local Dask cluster (default: the cores)")
    where.add_argument("--scheduler", metavar="ADDRESS", help="a running Dask scheduler, e.g. tcp://host:8786")
    sw.add_argument("--dry-run", action="store_true", help="print the cells (and which are finished), run nothing")
    sw.add_argument("--keep-runs", action="store_true", help="also write each cell's run folder under OUT/runs/")
    sw.add_argument("--no-plots", action="store_true", help="do not draw the figures at the end")
    _progress_options(sw)
    sp = sub.add_parser("sweep-plot", help="figures of a study's results (a metric against the swept keys)")
    sp.add_argument("folder", type=Path, help="the study's folder (with results.parquet)")
    sp.add_argument("--metric", default="J", help="the column to draw (default J)")
    sp.add_argument("--out", type=Path, help="where the PNG files go (default: FOLDER/figures)")

    add_animate_parser(sub)
    pa.add_argument("--publish", type=Path, metavar="DIR",
                    help="also copy the table, results and figures into DIR (the docs use docs/paper)")
    return ap


def _progress_options(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--progress", choices=PROGRESS_MODES, default="auto",
                    help="progress display: a bar on a terminal and a line every 10 s otherwise (auto), "
                         "always a bar, always lines (plain), or none")
    ap.add_argument("--quiet", action="store_true", help="no progress display (--progress none)")


def _number_or_list(text: str) -> object:
    """A number or a [list] of numbers, read as --set reads them (pi, inf)."""
    try:
        return parse_value(text, "value")
    except SpecError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[-1]) from None


def _controller_options(ap: argparse.ArgumentParser) -> None:
    gains = ap.add_argument_group(
        "controller gains and weights (given, they win over the problem's parameters of the same name, "
        "which win over the controller's own defaults; summary.json's controller_settings says what was used)")
    gains.add_argument("--kp", type=float, help="pd: stiffness Kp of (65) (default: the problem's kp, else 1)")
    gains.add_argument("--kd", type=float, help="pd: damping Kd of (65) (default: the problem's kd, else 5)")
    gains.add_argument("--input-weight", type=float, dest="input_weight",
                       help="mpc: phi, the input weight of the cost (62) (default: the problem's phi, else 0.1)")
    gains.add_argument("--rate-weight", type=_number_or_list, dest="rate_weight", metavar="W",
                       help="mpc, pointwise: input-rate weight, a number or [one per input] (0: the paper's "
                            "formulation; default: the problem's rate_weight, else 0)")
    gains.add_argument("--rate-max", type=_number_or_list, dest="rate_max", metavar="R",
                       help="mpc, pointwise: input-rate bound [units of u per s], a number or [one per input] "
                            "(inf: none; default: the problem's rate_max, else none)")
    gains.add_argument("--reference", choices=POINTWISE_REFERENCES,
                       help="pointwise: u_ref of its cost |u - u_ref|^2 (default: the problem's "
                            "pointwise_reference, else zero)")
    g = ap.add_argument_group("controller options (pointwise, mpc)")
    g.add_argument("--solver", help="QP solver by name (DAQP, OSQP, CLARABEL, ...; default DAQP for the "
                                        "pointwise CLF-QP and the MPC's condensed QP, OSQP for its sparse QP)")
    g.add_argument("--horizon", type=float, help="MPC prediction horizon T [s] (default 0.5)")
    g.add_argument("--intervals", type=int, help="MPC intervals N over the horizon (default 25)")
    g.add_argument("--sqp-iterations", type=int, dest="sqp_iterations", help="SQP iteration cap per level (default 10)")
    g.add_argument("--sqp-backtracks", type=int, dest="sqp_backtracks",
                   help="step lengths the SQP's line search tries: 1, 1/2, ..., 1/2^(k-1) (default 8)")
    g.add_argument("--sqp-rescue", type=int, dest="sqp_rescue",
                   help="MPC: SQP iterations a level goes on for where its result would be replaced by its "
                        "warm start (default 0: none; docs/realtime.md)")
    g.add_argument("--mode", choices=list(MPC_MODES),
                   help="MPC mode (docs/realtime.md; default: default): "
                        + "; ".join(f"{name}: {MODE_SUMMARIES[name]}" for name in MPC_MODES))
    g.add_argument("--deadline", type=float, help="MPC per-step time budget [s]")
    g.add_argument("--condensed", action=argparse.BooleanOptionalAction, default=None,
                   help="MPC levels solve the condensed QP (dynamics eliminated; the realtime mode's default, "
                        "DAQP) or, with --no-condensed, the sparse QP (default: the mode's)")
    g.add_argument("--compiled-sqp", action=argparse.BooleanOptionalAction, default=None, dest="compiled_sqp",
                   help="MPC levels run their SQP loop compiled whole with DAQP's C library (the realtime and "
                        "codegen modes' default where it can run) or, with --no-compiled-sqp, in Python")


def controller_options(args: argparse.Namespace, controller: str) -> dict:
    """The controller options given on the command line; an option the controller lacks is an error."""
    keys = dict.fromkeys(o for entry in CONTROLLERS.values() for o in entry.cli_options)   # every controller's
    given = {k: getattr(args, k) for k in keys if getattr(args, k, None) is not None}
    for key in given:
        if key not in CONTROLLERS[controller].cli_options:
            allowed = ", ".join("--" + o.replace("_", "-") for o in CONTROLLERS[controller].cli_options) or "none"
            raise SpecError(f"--{key.replace('_', '-')}",
                            f"does not apply to controller {controller!r} (its options: {allowed})")
    return given


def version() -> str:
    """The installed distribution's version ("unknown" for a checkout that is not installed)."""
    try:
        return metadata.version("lexmpc")
    except metadata.PackageNotFoundError:
        return "unknown (not installed: pip install -e .)"


def as_text(value: object) -> str:
    """A parameter value as ``--set`` and run files read it (``inf``, not JSON's ``Infinity``)."""
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(as_text(v) for v in value) + "]"
    return json.dumps(value)


def _fail(msg: str) -> int:
    print(f"lexmpc: error: {msg}", file=sys.stderr)
    return USAGE_ERROR


def cmd_problems(args: argparse.Namespace) -> int:
    """``lexmpc problems [PROBLEM]``: the plugins, or one problem's parameters."""
    found = plugins()
    if args.problem is None:
        width = max(map(len, found), default=0)
        for name, plugin in sorted(found.items()):
            print(f"{name:<{width}}  {plugin.summary}")
        return 0
    if args.problem not in found:
        raise UnknownNameError("problem", args.problem, found)
    plugin = found[args.problem]
    print(f"{plugin.name}: {plugin.summary}\nparameters (override with --set KEY=VALUE):")
    for key, value in plugin.parameter_defaults().items():
        doc = plugin.docs.get(key, "")
        print(f"  {key:<14} {as_text(value) if value is not None else 'derived':<28} {doc}")
    return 0


def _ended(summary: dict) -> int:
    """The exit status of a run: 3 diverged, 130 interrupted, else 0."""
    return DIVERGED if summary.get("diverged") else INTERRUPTED if summary.get("interrupted") else 0


def cmd_run(args: argparse.Namespace) -> int:
    """``lexmpc run PROBLEM --controller NAME [--config RUN.toml]``: one closed loop, written to a run directory."""
    config = RunConfig.load(args.config) if args.config is not None else RunConfig()
    where = config.source or "--config"
    problem = args.problem or config.problem
    if problem is None:
        raise SpecError("problem", "give the problem (lexmpc run PROBLEM ...) or 'problem' in a --config file; "
                                   "'lexmpc problems' lists them")
    controller = args.controller or config.controller
    if controller is None:
        raise SpecError("--controller", f"give one of {', '.join(CONTROLLERS)} (or 'controller' in a --config file)")
    if controller not in CONTROLLERS:
        raise UnknownNameError(f"{where}: controller", controller, CONTROLLERS)
    duration = args.duration if args.duration is not None else config.duration
    out = args.out or Path("runs") / f"{problem}-{controller}"
    from_file = {}
    for key, value in config.options.items():
        if key not in CONTROLLERS[controller].cli_options:
            allowed = ", ".join(CONTROLLERS[controller].cli_options) or "none"
            raise SpecError(f"{where}: options.{key}", f"is not an option of controller {controller!r}"
                                                        f"{did_you_mean(key, CONTROLLERS[controller].cli_options)} "
                                                        f"(its options: {allowed})")
        from_file[key] = value
    given = controller_options(args, controller)
    options = {**from_file, **given}
    overrides = config.overrides(args.set)
    typed = {split_override(item)[0] for item in args.set}
    try:
        summary = run_and_write(problem, controller, overrides, out, duration, args.quiet, options,
                                overwrite=args.overwrite, progress=args.progress)
    except SpecError as exc:            # name the field as it was written: an option, --duration, the run file
        message = str(exc).split(": ", 1)[-1]
        if exc.field in given:
            raise SpecError("--" + exc.field.replace("_", "-"), message) from None
        if exc.field in from_file:
            raise SpecError(f"{where}: options.{exc.field}", message) from None
        if exc.field == "duration" and duration is not None:
            raise SpecError("--duration" if args.duration is not None else f"{where}: duration", message) from None
        if exc.field in config.parameters and exc.field not in typed:
            raise SpecError(config.field_name(exc.field), message) from None
        raise
    print(summary_line(summary, out))
    return _ended(summary)


def cmd_plot(args: argparse.Namespace) -> int:
    """``lexmpc plot DIR... --out FIGDIR``: paper-style figures of runs."""
    from ..plotting import save_all
    for d in args.runs:
        if not (d / "trajectory.csv").is_file():
            return _fail(f"{d} is not a run directory (no trajectory.csv); make one with 'lexmpc run'")
    for path in save_all(args.runs, args.out):
        print(path)
    return 0


def cmd_paper(args: argparse.Namespace) -> int:
    """``lexmpc paper``: the paper's case study with every controller."""
    from ..experiments.paper import publish, reproduce
    check_output(args.out, overwrite=True)
    if args.publish:
        check_output(args.publish, overwrite=True, field="--publish")
    if args.workers is not None:
        whole_number("--workers", args.workers)
    overrides = RunConfig.load(args.config).overrides(args.set) if args.config is not None else args.set
    results = reproduce(args.out, overrides=overrides, duration=args.duration, quiet=args.quiet,
                        progress=args.progress, workers=args.workers)
    status = max((_ended(s) for s in results["summaries"].values()), default=0)
    if status:
        return status
    if args.publish:
        for path in publish(args.out, args.publish):
            print(path)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    """``lexmpc bench``: the MPC's modes timed against CasADi + IPOPT."""
    from ..controllers.mpc.modes import MODES
    from ..experiments.bench import run
    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    if not modes:
        return _fail(f"--modes: give at least one mode; valid modes: {', '.join(MODES)}")
    for m in modes:
        if m not in MODES:
            raise UnknownNameError("--modes", m, MODES)
    positive("--duration", args.duration)
    positive("--growth-duration", args.growth_duration)
    whole_number("--every", args.every)
    if args.out.exists() and args.out.is_dir():
        return _fail(f"--out: {args.out} is a folder; give the path of the JSON file")
    check_output(args.out.parent / f".{args.out.name}.probe", overwrite=True)
    if "codegen" in modes:
        from ..controllers.mpc.native_sqp import daqp_location
        from ..model.compiled import compiler
        if compiler() is None or daqp_location() is None:     # the codegen mode runs CVXPYgen's solvers
            from ..qp.codegen import require_cvxpygen
            require_cvxpygen()
    if not args.no_reference:
        from ..model.symbolic import require_casadi
        require_casadi("bench", "the CasADi/IPOPT reference solver")
    if args.panda_duration != 0:
        positive("--panda-duration", args.panda_duration)
    if args.scenarios != 0:
        whole_number("--scenarios", args.scenarios)
        positive("--scenario-duration", args.scenario_duration)
    whole_number("--members", args.members)
    if args.short:
        args.duration, args.growth_duration, args.every, args.panda_duration = 0.2, 0.1, 3, 0.1
    run(args.duration, modes, not args.no_reference, not args.no_growth, args.growth_duration, args.every, args.out,
        with_parts=not args.no_parts, panda_duration=args.panda_duration, scenarios=args.scenarios,
        scenario_duration=args.scenario_duration, members=args.members)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    """``lexmpc sweep STUDY.toml --out DIR``: a study's cells on Dask, resumable (docs/sweeps.md)."""
    import signal

    from ..experiments.study import Study
    from ..experiments.sweep import ProgressLine, dry_run, require_sweep, summary_text, sweep
    study = Study.load(args.study)
    if args.workers is not None:
        whole_number("--workers", args.workers)
    if args.dry_run:
        dry_run(study, args.out)
        return 0
    require_sweep()
    if args.out.exists() and not args.out.is_dir():
        return _fail(f"--out: {args.out} is a file; give a folder")

    def stop(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        report = sweep(study, args.out, args.workers, args.scheduler, args.keep_runs,
                       progress=None if args.progress == "none" else ProgressLine())
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(summary_text(report, args.out))
    if report.table is not None and not args.no_plots and not report.interrupted:
        from ..exceptions import MissingExtraError
        from ..experiments.sweep_plot import plot_study
        try:
            for path in plot_study(args.out):
                print(path)
        except MissingExtraError as exc:        # the results are written; only the figures are missing
            print(f"lexmpc: no figures: {exc}", file=sys.stderr)
    return INTERRUPTED if report.interrupted else 0


def cmd_sweep_plot(args: argparse.Namespace) -> int:
    """``lexmpc sweep-plot DIR``: the study's figures."""
    from ..experiments.sweep_plot import plot_study
    for path in plot_study(args.folder, args.metric, args.out):
        print(path)
    return 0


COMMANDS = {"problems": cmd_problems, "run": cmd_run, "plot": cmd_plot, "paper": cmd_paper, "bench": cmd_bench,
            "sweep": cmd_sweep, "sweep-plot": cmd_sweep_plot, "animate": cmd_animate}


def main(argv: Sequence[str] | None = None) -> int:
    """The ``lexmpc`` command; returns the exit status (module docstring)."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="lexmpc: %(levelname)s: %(message)s")
    try:
        if getattr(args, "controller", None) is not None and args.controller not in CONTROLLERS:
            raise UnknownNameError("--controller", args.controller, CONTROLLERS)
        if getattr(args, "quiet", False):
            args.progress = "none"
        return COMMANDS[args.command](args)
    except SpecError as exc:
        return _fail(str(exc))
    except ImportError as exc:           # an optional extra a problem or mode needs (the message says which)
        return _fail(str(exc))
    except LexMPCError as exc:
        print(f"lexmpc: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:            # outside a simulation (which ends itself cleanly): nothing written
        print("lexmpc: interrupted", file=sys.stderr)
        return INTERRUPTED
    except BrokenPipeError:              # the reader went away (lexmpc problems | head -1): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
