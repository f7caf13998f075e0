"""How the ``lexmpc`` command ends, through the real command: a diverging run exits 3 and SIGINT or
SIGTERM exits 130, each with the partial run written and marked; an existing run folder is refused
unless --overwrite (and then nothing of the old run is kept); an unwritable folder is refused before
the simulation; a reader that goes away ends the output quietly; a missing extra is refused before
anything runs."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lexmpc.cli import main

LEXMPC = [sys.executable, "-m", "lexmpc.cli"]


def _run(args, **kw):
    return subprocess.run(LEXMPC + args, capture_output=True, text=True, timeout=300, **kw)


def _summary(folder: Path) -> dict:
    return json.loads((folder / "summary.json").read_text())


def _rows(folder: Path) -> int:
    return len((folder / "trajectory.csv").read_text().splitlines()) - 1


def test_a_diverging_run_exits_3_with_the_partial_run(tmp_path):
    out = tmp_path / "run"
    r = _run(["run", "cart-arm", "--controller", "nominal", "--duration", "3", "--set", "dq0=[10, 10, -10]",
              "--out", str(out), "--quiet"])
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr and "diverged" in r.stdout
    s = _summary(out)
    assert s["diverged"] is True and not s["interrupted"] and s["stop_reason"]
    assert 0 < s["steps"] < 150 and _rows(out) == s["steps"]


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_ends_the_run_with_exit_130_and_the_partial_run(tmp_path, sig):
    out = tmp_path / "run"
    # 600 s (30000 steps): the realtime mode's compiled loop takes about 1 ms a step, so that the run is
    # still going when the signal comes
    args = ["run", "cart-arm", "--controller", "mpc", "--mode", "realtime", "--duration", "600", "--out", str(out),
            "--progress", "none"]
    proc = subprocess.Popen(LEXMPC + args,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6.0)                           # imports, set-up and some steps
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stdout
    s = _summary(out)
    assert s["interrupted"] is True and not s["diverged"] and signal.Signals(sig).name in s["stop_reason"]
    assert 0 < s["steps"] < 30000 and _rows(out) == s["steps"]
    assert s["failures"] == 0                  # an interrupted solve is not counted as a failure


def test_an_existing_run_folder_is_refused_unless_overwrite(tmp_path):
    out = tmp_path / "run"
    args = ["run", "point-mass", "--controller", "pd", "--duration", "0.2", "--out", str(out), "--quiet"]
    assert _run(args).returncode == 0
    before = (out / "summary.json").read_text()
    (out / "foreign.txt").write_text("not lexmpc's")
    r = _run(args)
    assert r.returncode == 2 and "--out" in r.stderr and "--overwrite" in r.stderr
    assert (out / "summary.json").read_text() == before          # untouched
    r = _run(args + ["--overwrite"])
    assert r.returncode == 0, r.stderr
    assert len(r.stdout.splitlines()) == 1 and str(out) in r.stdout             # one summary line
    assert sorted(p.name for p in out.iterdir()) == ["run.toml", "summary.json", "trajectory.csv"]  # nothing foreign
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]                   # no temporary folder left


def test_an_unwritable_folder_is_refused_before_the_run(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    import lexmpc.problem.problem as problem_module

    def no_run(*args, **kwargs):
        raise AssertionError("the simulation ran")

    monkeypatch.setattr(problem_module, "simulate", no_run)
    code = main(["run", "point-mass", "--controller", "pd", "--out", str(blocker / "run"), "--quiet"])
    assert code == 2


def test_a_reader_that_goes_away_ends_the_listing_quietly():
    r = subprocess.run(" ".join(LEXMPC + ["problems", "cart-arm"]) + " | head -1", shell=True, capture_output=True,
                       text=True, timeout=120, executable="/bin/bash")
    assert r.stdout.startswith("cart-arm:") and "Traceback" not in r.stderr and "BrokenPipe" not in r.stderr


def test_a_missing_extra_is_refused_before_anything_runs(monkeypatch, capsys, tmp_path):
    import lexmpc.problem.problem as problem_module

    def no_run(*args, **kwargs):
        raise AssertionError("the simulation ran")

    monkeypatch.setattr(problem_module, "simulate", no_run)
    monkeypatch.setitem(sys.modules, "cvxpygen", None)
    # the codegen mode's CVXPYgen solvers (OSQP named; its compiled SQP needs no CVXPYgen)
    code = main(["run", "cart-arm", "--controller", "mpc", "--mode", "codegen", "--solver", "OSQP",
                 "--out", str(tmp_path / "r")])
    assert code == 2 and "pip install 'lexmpc[codegen]'" in capsys.readouterr().err
    monkeypatch.setitem(sys.modules, "casadi", None)
    import lexmpc.experiments.bench as bench

    def no_bench(*args, **kwargs):
        raise AssertionError("the benchmark ran")

    monkeypatch.setattr(bench, "run", no_bench)
    code = main(["bench", "--short", "--out", str(tmp_path / "b.json")])
    assert code == 2 and "pip install 'lexmpc[bench]'" in capsys.readouterr().err
    # without a compiler the codegen mode runs CVXPYgen's solvers: refused before the benchmark runs
    monkeypatch.setenv("LEXMPC_COMPILE", "0")
    code = main(["bench", "--short", "--no-reference", "--modes", "codegen", "--out", str(tmp_path / "b.json")])
    assert code == 2 and "pip install 'lexmpc[codegen]'" in capsys.readouterr().err


def test_no_partial_folder_is_left_when_writing_fails(tmp_path, monkeypatch):
    """The run is written into a temporary folder that replaces the old one at the end."""
    import lexmpc as lm
    from lexmpc.runs import write_run
    problem = lm.load_problem("point-mass", {"duration": 0.2})
    log = problem.simulate(problem.controller("pd"), progress="none")
    out = tmp_path / "run"
    write_run(problem, log, out)
    before = (out / "trajectory.csv").read_text()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("lexmpc.runs.json.dumps", broken)
    with pytest.raises(OSError):
        write_run(problem, log, out)
    assert (out / "trajectory.csv").read_text() == before           # the old run stands, whole
    assert sorted(os.listdir(tmp_path)) == ["run"]
