"""How lexmpc ends when things go wrong: the figures of docs/architecture.md, "When things go wrong".

    python scripts/failure_figures.py                 # all three tables (about 2 minutes)
    python scripts/failure_figures.py faults bounds   # some of them

``faults``: solver faults injected at rate p into every controller and MPC mode (the faulty solver
of tests/test_fault_injection.py: exceptions of seven types, infeasible statuses, NaN solutions in
turn): the faults injected, the solvers' own failures, the failed solves counted by the steps and by
summary.json, and whether the loop completed with finite inputs inside their bounds.

``bounds``: closed loops of every controller and mode on the cart-arm with u_max = 6 (binding):
the largest excess of the solvers' inputs over the bounds before clipping, the steps clipped, and
max(|u| - u_max) of the inputs applied.

``probes``: malformed or hostile uses through the real command and the Python API, each with how
it ends (exit status or exception, and the message's first line).
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
LEXMPC = [sys.executable, "-m", "lexmpc.cli"]


def faults() -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_fault_injection import CASES, FaultySolver

    import lexmpc as lm
    from lexmpc.runs import summarize

    print("| case | p | steps | injected | solvers' own | counted by steps | summary.json total | loop completed |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for case, (name, options, duration) in CASES.items():
        for p in (0.1, 0.5, 1.0):
            problem = lm.load_problem("cart-arm", ["u_max=12"])
            ctrl = problem.controller(name, **options)
            ctrl.solver = FaultySolver(ctrl.solver, p)
            log = problem.simulate(ctrl, duration=duration, progress="none")
            counted = sum(lv.qp_failures for r in log.results for lv in r.levels)
            total = summarize(problem, log)["solver_failures"]["total"]
            done = (len(log.t) == round(duration / problem.scenario.dt) and not log.diverged
                    and bool(np.all(np.isfinite(log.u))) and bool(np.all(np.abs(log.u) <= problem.system.u_max)))
            print(f"| {case} | {p} | {len(log.t)} | {ctrl.solver.injected} | {ctrl.solver.genuine} | {counted} | "
                  f"{total} | {'yes' if done else 'NO'} |")
    for name in ("nominal", "pd"):
        for p in (0.1, 0.5, 1.0):
            problem = lm.load_problem("point-mass", ["q_max=[0.2, inf]"])
            law = problem.controller(name)
            law.filter.solver = FaultySolver(law.filter.solver, p)
            log = problem.simulate(law, duration=3.0, progress="none")
            counted = sum(r.solver_failures for r in log.results)
            total = summarize(problem, log)["solver_failures"]["total"]
            print(f"| {name} safety filter | {p} | {len(log.t)} | {law.filter.solver.injected} | "
                  f"{law.filter.solver.genuine} | {counted} | {total} | {'yes' if len(log.t) == 150 else 'NO'} |")


def bounds(duration: float = 2.0) -> None:
    import lexmpc as lm

    print(f"cart-arm, u_max = 6, {duration:g} s")
    print("| controller | steps at a bound | largest excess before clipping | steps clipped | max(abs(u) - u_max) |")
    print("| --- | --- | --- | --- | --- |")
    for name, options in [("nominal", {}), ("pd", {}), ("pointwise", {}), ("pointwise", {"solver": "CLARABEL"}),
                          ("mpc", {}), ("mpc", {"mode": "realtime"}), ("mpc", {"mode": "converged"}),
                          ("mpc", {"mode": "reference"})]:
        problem = lm.load_problem("cart-arm", ["u_max=6", f"duration={duration}"])
        log = problem.simulate(problem.controller(name, **options), progress="none")
        excess = [r.bound_excess for r in log.results]
        at_bound = int(np.sum(np.any(np.abs(log.u) >= 6.0 - 1e-9, axis=1)))
        label = name + "".join(f" {k}={v}" for k, v in options.items())
        print(f"| {label} | {at_bound} | {max(excess):.2e} | {sum(e > 0 for e in excess)} | "
              f"{float(np.max(np.abs(log.u) - 6.0)):.2e} |")


def _cli(args: list[str], cwd: str) -> tuple[str, str]:
    r = subprocess.run(LEXMPC + args, capture_output=True, text=True, cwd=cwd, timeout=600)
    return _ending(r.returncode, r.stdout, r.stderr)


def _ending(code: int, stdout: str, stderr: str) -> tuple[str, str]:
    lines = [ln for ln in (stderr.splitlines() + stdout.splitlines()) if ln.strip()]
    errors = [ln for ln in lines if "error" in ln or "diverged" in ln or "interrupted" in ln]
    said = (errors or lines or [""])[-1]
    if "Traceback" in stderr:
        said = "TRACEBACK: " + said
    return f"exit {code}", said[:150]


def _api(call) -> tuple[str, str]:
    try:
        out = call()
    except Exception as exc:
        field = getattr(exc, "field", None)
        return type(exc).__name__ + (f" (field {field!r})" if field else ""), str(exc).splitlines()[0][:150]
    return "accepted", repr(out)[:150]


def probes() -> None:
    import lexmpc as lm
    from lexmpc.problems.cart_arm import CartArm

    rows: list[tuple[str, str, str]] = []
    tmp = tempfile.mkdtemp(prefix="lexmpc-probes-")
    run = ["run", "cart-arm", "--controller", "nominal", "--quiet"]
    Path(tmp, "a-file").write_text("a regular file\n")
    for label, args in [
            ("diverging plant (dq0 = [10, 10, -10])", ["run", "cart-arm", "--controller", "nominal", "--duration", "3",
                                                       "--set", "dq0=[10, 10, -10]", "--quiet", "--out", "div"]),
            *[(f"--set {s}", run + ["--set", s, "--out", "bad"]) for s in
              ["g=inf", "substeps=inf", "m0=10**400", "L1=1e308", "q0=[10**400,0,0]", "phi=-1", "phi=inf",
               "q0=[True,0,0]", "eps.cart=-1", "hc=inf", "q0=[inf,0,0]", "m0=1e400", "foo=1"]],
            ("cart-chain --set n=inf", ["run", "cart-chain", "--controller", "nominal", "--set", "n=inf", "--quiet"]),
            ("cart-chain --set n=1.5", ["run", "cart-chain", "--controller", "nominal", "--set", "n=1.5", "--quiet"]),
            ("a key twice", run + ["--set", "m0=1", "--set", "m0=2"]),
            ("--duration 0.001", run + ["--duration", "0.001", "--out", "short"]),
            ("--out under a regular file", run + ["--out", "a-file/run"]),
            ("--mode foo", ["run", "cart-arm", "--controller", "mpc", "--mode", "foo", "--quiet"]),
            ("--solver ''", ["run", "cart-arm", "--controller", "mpc", "--solver", "", "--quiet"])]:
        code, said = _cli(args, tmp)
        if "--out" in args and Path(tmp, args[args.index("--out") + 1], "summary.json").is_file():
            summary = json.loads(Path(tmp, args[args.index("--out") + 1], "summary.json").read_text())
            said = f"summary.json: diverged={summary['diverged']}, steps={summary['steps']}, " \
                   f"stop_reason={summary['stop_reason']!r}"
        rows.append((f"`lexmpc {' '.join(args[:2])} ...` {label}", code, said))
    # an existing run folder with a foreign file, then --overwrite
    args = ["run", "point-mass", "--controller", "pd", "--duration", "0.2", "--out", "kept", "--quiet"]
    _cli(args, tmp)
    Path(tmp, "kept", "foreign.txt").write_text("not a run file\n")
    rows.append(("an existing run folder (with a foreign file)", *_cli(args, tmp)))
    code, _ = _cli(args + ["--overwrite"], tmp)
    files = ", ".join(sorted(p.name for p in Path(tmp, "kept").iterdir()))
    rows.append(("... with --overwrite", code, f"files now: {files}"))
    # a reader that goes away
    with subprocess.Popen(LEXMPC + ["problems", "cart-arm"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as proc:
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.readline()
        proc.stdout.close()
        err = proc.stderr.read()
        proc.wait()
    rows.append(("`lexmpc problems cart-arm | head -1`", f"exit {proc.returncode}",
                 "TRACEBACK" if "Traceback" in err else f"stderr: {err.strip()[:100]!r}"))
    # SIGINT during an MPC run (a solve is often in progress)
    out = Path(tmp, "sigint")
    with subprocess.Popen(LEXMPC + ["run", "cart-arm", "--controller", "mpc", "--duration", "60", "--out", str(out),
                                    "--progress", "none"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                          text=True) as proc:
        time.sleep(6.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    code, said = _ending(proc.returncode, stdout, stderr)
    rows.append(("SIGINT 6 s into `lexmpc run cart-arm --controller mpc --duration 60`", code,
                 f"{said} (summary: interrupted={summary.get('interrupted')}, steps={summary.get('steps')})"))

    arm = CartArm()
    spec = lm.load_problem("cart-arm").hierarchy
    x0 = np.zeros(6)
    task = lm.Task("cart", arm.cart_position())
    refs = lm.load_problem("cart-arm").references()

    def first_step(make, output, setpoint=(0.5,)):
        h = lm.Hierarchy([[lm.Task("bad", output)]])
        return make(arm, h).step(0.0, x0, lm.References(h, {"bad": list(setpoint)}))

    def solver_calls_of_nan_time():
        mpc = lm.LexMPC(arm, spec)
        calls = {"n": 0}
        real = mpc.solver.solve

        def counted(backend):
            calls["n"] += 1
            return real(backend)
        mpc.solver.solve = counted
        try:
            mpc.step(float("nan"), x0, refs)
        except lm.SpecError as exc:                # refused: say so, with the solver calls made before
            raise lm.SpecError(exc.field, f"{str(exc).split(': ', 1)[1]} ({calls['n']} solver calls)") from None
        return f"{calls['n']} solver calls"

    def trajectory(name):
        problem = lm.load_problem("cart-arm", {"duration": 0.5})
        bad = lm.Trajectory(lambda t: [np.inf if t > 0.2 else 0.5], 1)
        references = lm.References(problem.hierarchy, {**problem.scenario.setpoints, "cart": bad})
        return lm.simulate(problem.system, problem.controller(name), x0, references, 0.5, progress="none")

    norm = lm.Output(lambda q: np.linalg.norm(q[..., :2], axis=-1, keepdims=True), 1)
    for label, call in [
            ("Hierarchy([task])", lambda: lm.Hierarchy([task])),
            ("Output(h, 'abc')", lambda: lm.Output(lambda q: q[..., :1], "abc")),
            ("CartArm(u_max=[1, 2])", lambda: CartArm(u_max=[1, 2])),
            ("ResClf(0, 1.0)", lambda: lm.ResClf(0, 1.0)),
            ("Output whose dim (2) disagrees with h",
             lambda: first_step(lm.MinNormLaw, lm.Output(lambda q: q[..., :1], 2), [0.5, 0.5])),
            ("MinNormLaw(...)(0, NaN state, refs)", lambda: lm.MinNormLaw(arm, spec)(0.0, np.full(6, np.nan), refs)),
            ("LexMPC.step(t=nan)", lambda: solver_calls_of_nan_time()),
            ("inf Trajectory from t = 0.2 s, pointwise", lambda: trajectory("pointwise")),
            ("inf Trajectory from t = 0.2 s, nominal", lambda: trajectory("nominal")),
            ("output with np.linalg.norm, nominal", lambda: first_step(lm.MinNormLaw, norm)),
            ("output with np.linalg.norm, mpc", lambda: first_step(lm.LexMPC, norm))]:
        rows.append((f"`{label}`", *_api(call)))
    print("| probe | ends with | message |")
    print("| --- | --- | --- |")
    for probe, ending, message in rows:
        print(f"| {probe} | {ending} | {message.replace('|', '/')} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    tables = ["faults", "bounds", "probes"]
    # no choices= here: Python 3.11's argparse checks an empty nargs="*" against them and refuses it
    ap.add_argument("tables", nargs="*", metavar="{faults,bounds,probes}", help="the tables (default: all)")
    args = ap.parse_args(argv)
    unknown = [name for name in args.tables if name not in tables]
    if unknown:
        ap.error(f"unknown table {unknown[0]!r}; choose from {', '.join(tables)}")
    for name in args.tables or tables:
        print(f"\n## {name}\n")
        {"faults": faults, "bounds": bounds, "probes": probes}[name]()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
