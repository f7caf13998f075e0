"""The real-time machinery: the direct OSQP path equals problem.solve, the modes keep the first-step
rows exact, the deadline keeps the best feasible input and is counted, and the benchmark runs."""
import json

import numpy as np
import pytest

from lexmpc import LexMPC, Status, TaskSpace, load_problem
from lexmpc.cli import main
from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout, terminal_values
from lexmpc.controllers.mpc.level_nlp import LevelNLP
from lexmpc.controllers.mpc.modes import MODES
from lexmpc.controllers.rows import first_step_rows
from lexmpc.exceptions import SpecError
from lexmpc.experiments.bench import row_violations
from lexmpc.qp import QPSolver

FAST = dict(horizon=0.2, intervals=10)


def level_data(problem, mpc, t, x, refs):
    grid = Grid.build(t, mpc.h, mpc.N, refs, problem.hierarchy.names)
    X, U = nominal_rollout(problem.system, mpc.nominal.kappa, x, grid, refs, mpc.substeps)
    ts = TaskSpace(problem.system, problem.hierarchy, t, x, refs.at(t))
    level = mpc.levels[0]
    lp = LevelNLP(problem.system, level.cost_tasks, problem.hierarchy.tasks, grid, x, 0.1, mpc.substeps,
                  terminal_values(problem.system, problem.hierarchy.tasks, X[-1], grid))
    rng = np.random.default_rng(0)
    mu = rng.uniform(0, 5, len(problem.hierarchy.tasks))           # exercise the curvature rows too
    return level.qp, lp.linearize(X, U, mu), first_step_rows(ts, problem.hierarchy, 1, None)


def test_direct_path_equals_problem_solve():
    """CVXPY's compiled map applied by lexmpc (and OSQP updated in place) gives the solution, the
    multipliers and the statuses of problem.solve, on two different data sets in a row."""
    problem = load_problem("cart-arm")
    refs = problem.references()
    settings = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 50000}
    checked = LexMPC(problem.system, problem.hierarchy, condensed=False, **FAST)      # the sparse QP: the
    direct = LexMPC(problem.system, problem.hierarchy, condensed=False, **FAST)       # direct path's QP
    for x in (np.array([0, np.pi / 6, np.pi / 3, 0, 0, 0]), np.array([0.2, 0.4, 1.2, 0.3, -0.5, 0.8])):
        qp_c, lin, rows = level_data(problem, checked, 0.0, x, refs)
        qp_d, _, _ = level_data(problem, direct, 0.0, x, refs)
        qp_c.set(lin, rows)
        qp_d.set(lin, rows)
        out_c = qp_c.solve(QPSolver("OSQP", settings))
        out_d = qp_d.solve(QPSolver("OSQP", settings, path="direct"))
        assert out_c.ok and out_d.ok
        Xc, Uc, mu_c = qp_c.solution()
        Xd, Ud, mu_d = qp_d.solution()
        assert np.max(np.abs(Uc - Ud)) < 1e-8 and np.max(np.abs(Xc - Xd)) < 1e-8
        assert np.max(np.abs(mu_c - mu_d)) < 1e-6 * max(1.0, np.max(np.abs(mu_c)))


@pytest.mark.parametrize("mode", ["realtime", "converged"])
def test_modes_keep_the_first_step_rows_exact(mode):
    problem = load_problem("cart-arm", {"duration": 0.4})
    mpc = LexMPC(problem.system, problem.hierarchy, mode=mode, **FAST)
    log = problem.simulate(mpc, progress=False)
    assert log.failures == 0
    v = row_violations(problem, log)
    assert v["clf_rows"] <= 1e-7 and v["priority_rows"] <= 1e-7


def test_a_deadline_keeps_the_best_feasible_input_and_is_counted():
    """A budget too small for any level: level 1 still runs its first iteration (its warm start is
    feasible), later levels are skipped, every step counts a deadline hit, and the rows still hold."""
    problem = load_problem("cart-arm", {"duration": 0.2})
    mpc = LexMPC(problem.system, problem.hierarchy, mode="realtime", deadline=1e-6, **FAST)
    log = problem.simulate(mpc, progress=False)
    assert log.deadline_hits == len(log.t) and log.failures == 0 and log.fallbacks == 0
    # the last level ran out of time: inside its SQP (DEADLINE) or before it started (SKIPPED)
    assert all(s[-1] in (Status.DEADLINE, Status.SKIPPED) for s in log.status)
    v = row_violations(problem, log)
    assert v["clf_rows"] <= 1e-7


def test_modes_are_documented_and_unknown_ones_refused():
    assert {"default", "realtime", "converged", "reference"} <= set(MODES)
    assert main(["bench", "--modes", "nope", "--no-reference", "--no-growth"]) == 2


@pytest.mark.slow
def test_the_short_benchmark_runs_and_writes_its_figures(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--short", "--no-growth", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    for mode in ("realtime", "converged"):
        m = r["modes"][mode]
        assert m["timing"]["median_ms"] > 0 and np.isfinite(m["J"]) and m["violations"]["clf_rows"] <= 1e-7
    assert "skipped" in r["reference"] or r["reference"]["max_abs_u_difference_cold"] < 1e-4
    assert list(r["speed_probe_s"]) == ["start", "after_modes", "end"] and min(r["speed_probe_s"].values()) > 0
    assert r["compile_flags"].startswith("-O") or r["compile_flags"].startswith("none")
    if "timing" in r["panda"]:                    # the machine's speed around the Panda's realtime loop
        assert set(r["panda"]["speed_probe_s"]) == {"before", "after_realtime"}
        assert r["panda"]["codegen"]["fallbacks"] == 0 and r["panda"]["codegen"]["timing"]["median_ms"] > 0
        jl = r["panda"]["joint_limits"]          # the converged mode beside the realtime one, with the limits
        assert jl["converged"]["fallbacks"] == 0 and jl["converged"]["level_sqp"] == "python"
        assert jl["J_ratio_realtime_over_converged"] == jl["J"] / jl["converged"]["J"]
    assert r["modes"]["converged"]["level_sqp"] == "python"
    if r["modes"]["realtime"]["level_sqp"] == "c":   # the compiled loop, with its Python twin beside it
        py = r["python_sqp"]
        assert py["level_sqp"] == "python" and py["ratio_over_compiled"] > 0 and py["violations"]["clf_rows"] <= 1e-7
        inter = py["interleaved"]            # the two loops stepped in turn on the same states
        assert inter["level_sqp"] == "c" and inter["ratio_of_medians"] > 0 and inter["max_abs_u_difference"] < 1e-6


def test_the_benchmark_times_the_compiled_sqps_parts(tmp_path):
    """With the codegen mode's compiled SQP: its calls and their parts, and what is outside them."""
    out = tmp_path / "bench.json"
    assert main(["bench", "--short", "--no-growth", "--no-reference", "--no-parts", "--panda-duration", "0",
                 "--modes", "codegen", "--out", str(out)]) == 0
    m = json.loads(out.read_text())["modes"]["codegen"]
    if m["level_sqp"] != "c":
        pytest.skip("the compiled SQP is unavailable here")
    parts = m["compiled_sqp_ms_per_step"]
    assert parts["compiled SQP (whole call)"] >= parts["linearization and condensing"] + parts["DAQP"] > 0
    assert parts["outside the compiled SQP"] > 0 and m["qp"] == "DAQP (compiled)"


@pytest.mark.slow
def test_codegen_mode_matches_the_direct_path_and_reuses_its_cache(tmp_path, monkeypatch):
    """The CVXPYgen-generated solver gives the direct path's closed loop; a second controller loads
    the generated solvers from the disk cache instead of generating them again."""
    pytest.importorskip("cvxpygen", reason="the codegen mode needs the optional extra lexmpc[codegen]")
    monkeypatch.setenv("LEXMPC_CACHE", str(tmp_path))
    problem = load_problem("cart-arm", {"duration": 0.1})
    small = dict(horizon=0.1, intervals=5)
    logs = {}
    for mode in ("codegen", "realtime"):      # OSQP named: the CVXPYgen solvers, not the compiled SQP
        solver = {"solver": "OSQP"} if mode == "codegen" else {}
        logs[mode] = problem.simulate(LexMPC(problem.system, problem.hierarchy, mode=mode, **small, **solver),
                                      progress=False)
    assert logs["codegen"].failures == 0
    assert np.max(np.abs(logs["codegen"].u - logs["realtime"].u)) < 1e-4
    assert row_violations(problem, logs["codegen"])["clf_rows"] <= 1e-7
    again = LexMPC(problem.system, problem.hierarchy, mode="codegen", solver="OSQP", **small)
    problem.simulate(again, progress=False)
    fast = [level.qp.backend(again.solver) for level in again.levels]
    assert not any(f.generated for f in fast) and max(f.setup_time for f in fast) < 2.0


def test_the_line_search_takes_eight_halvings_so_long_horizons_still_iterate(tmp_path, capsys):
    """Over a 2 s horizon (N = 100) the realtime mode's first QP step needs a short step: with four
    halvings its line search finds no decrease and every level keeps its warm start after one QP; with
    the eight every mode now takes, each level makes its two iterations. ``sqp_backtracks`` is checked
    by name and reported."""
    problem = load_problem("cart-arm", {"duration": 0.1})
    iterations = {}
    for backtracks in (4, 8):
        mpc = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime",
                     horizon=2.0, intervals=100, sqp_backtracks=backtracks)
        log = problem.simulate(mpc, progress=False)
        assert log.fallbacks == 0 and mpc.info()["sqp_backtracks"] == backtracks
        iterations[backtracks] = {n for it in log.iterations for n in it}
    assert iterations == {4: {1}, 8: {2}}
    assert LexMPC(problem.system, problem.hierarchy, mode="realtime").sqp.max_backtracks == 8
    with pytest.raises(SpecError, match="sqp_backtracks"):
        LexMPC(problem.system, problem.hierarchy, mode="realtime", sqp_backtracks=0)
    assert main(["run", "cart-arm", "--controller", "mpc", "--sqp-backtracks", "0", "--duration", "0.02",
                 "--quiet", "--out", str(tmp_path / "run")]) == 2
    assert "--sqp-backtracks" in capsys.readouterr().err
