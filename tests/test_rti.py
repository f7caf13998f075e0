"""The real-time iteration (the MPC's ``rti`` mode, docs/realtime.md): each step prepares the next level
QPs around the shifted solutions before the state arrives, and the feedback solves them once at the
measured state. The closed loop keeps every guarantee of the other modes (first-step rows exact,
terminal bounds, input bounds), reaches the converged mode's J, times the feedback apart from the
preparation, and a step without a usable preparation runs the regular SQP."""

import json

import numpy as np
import pytest

from lexmpc import load_problem
from lexmpc.cli import main
from lexmpc.controllers.mpc.condensed_qp import CondensedLevelQP
from lexmpc.controllers.mpc.horizon import Grid
from lexmpc.experiments.bench import row_violations
from lexmpc.qp.backend import failed
from lexmpc.simulation import Log
from lexmpc.tasks.references import References


def closed_loop(mode, duration=1.0, **overrides):
    problem = load_problem("cart-arm", {"duration": duration, **overrides})
    mpc = problem.controller("mpc", mode=mode)
    return problem, mpc, problem.simulate(mpc, progress=False)


@pytest.fixture(scope="module")
def rti():
    return closed_loop("rti", 2.0)


def test_every_step_after_the_first_is_prepared_and_keeps_the_guarantees(rti):
    problem, mpc, log = rti
    assert not any(lv.prepared for lv in log.results[0].levels)            # nothing to prepare from
    assert all(lv.prepared and lv.iterations == 1 for r in log.results[1:] for lv in r.levels)
    assert log.prepared_levels == (len(log.t) - 1) * len(mpc.levels)
    assert log.fallbacks == 0 and log.failures == 0
    rows = row_violations(problem, log)
    assert rows["clf_rows"] <= 1e-9 and rows["priority_rows"] <= 1e-9
    # the terminal bounds within their relaxation 1e-7 + 1e-4 V* (V* < 0.1 on this loop)
    assert min(float(np.min(lv.terminal_margin)) for r in log.results for lv in r.levels) >= -1e-5
    lo, hi = problem.system.input_bounds()
    assert np.all(log.u >= lo - 1e-9) and np.all(log.u <= hi + 1e-9)


def test_the_feedback_solves_on_the_hessian_factorized_in_the_preparation(rti):
    """The prepared Hessian does not depend on x(t): each level's dense backend factorized it in the
    preparation, and every prepared feedback solved on that factorization."""
    _, mpc, log = rti
    prepared = sum(lv.prepared for r in log.results for lv in r.levels)
    used = sum(b.prepared_solves for lv in mpc.levels for b in lv.qp._backends.values())
    assert prepared > 0 and used == prepared


def test_its_closed_loop_reaches_the_converged_modes_cost(rti):
    """One QP per level and step, on the shifted linearization, tracks the SQP run to convergence."""
    problem, _, log = rti
    _, _, converged = closed_loop("converged", 2.0)
    J, Jc = log.metrics(problem.params["phi"])["J"], converged.metrics(problem.params["phi"])["J"]
    assert abs(J / Jc - 1.0) <= 0.02, (J, Jc)


def test_the_feedback_is_timed_apart_from_the_preparation(rti):
    _, _, log = rti
    prepared = [r for r in log.results[1:-1]]
    assert all(r.preparation_time > 0.0 and 0.0 < r.latency < r.solve_time for r in prepared)
    assert np.all(log.latency <= log.step_time) and np.all(log.latency[1:-1] < log.step_time[1:-1])
    other = Log.__new__(Log)                       # other controllers: the latency is the step time
    other.step_time, other.results = np.array([1.0, 2.0]), []
    assert np.array_equal(other.latency, other.step_time)


def test_a_step_without_its_preparation_runs_the_regular_sqp():
    problem = load_problem("cart-arm", {"duration": 1.0})
    mpc = problem.controller("mpc", mode="rti")
    refs = problem.references()
    x = np.concatenate([problem.scenario.q0, problem.scenario.dq0])
    mpc.step(0.0, x, refs)
    assert all(lv._prepared is not None for lv in mpc.levels)
    late = mpc.step(0.05, x, refs)                  # not the step prepared (t + h = 0.02)
    assert not any(lv.prepared for lv in late.levels) and late.fallback is None
    assert all(lv.status.usable for lv in late.levels)
    mpc.reset()                                     # a reset drops the preparation
    assert all(lv._prepared is None for lv in mpc.levels)
    again = mpc.step(0.07, x, refs)
    assert not any(lv.prepared for lv in again.levels) and again.fallback is None


def test_a_preparation_is_used_only_on_the_set_points_it_was_taken_with():
    """The preparation linearized the costs around the references of its time; new set-points at the
    feedback make it stale, and the step runs the regular SQP (equal set-points from another object
    do not)."""
    problem = load_problem("cart-arm", {"duration": 1.0})
    mpc = problem.controller("mpc", mode="rti")
    refs = problem.references()
    x = np.concatenate([problem.scenario.q0, problem.scenario.dq0])
    mpc.step(0.0, x, refs)
    same = References(problem.hierarchy, dict(refs.schedules))       # another object, the same values
    assert all(lv.prepared for lv in mpc.step(0.02, x, same).levels)
    name, schedule = next(iter(refs.schedules.items()))
    moved = References(problem.hierarchy, {**refs.schedules, name: schedule(0.0)[0] + 0.1})
    changed = mpc.step(0.04, x, moved)
    assert not any(lv.prepared for lv in changed.levels) and changed.fallback is None
    assert all(lv.status.usable for lv in changed.levels)
    again = mpc.step(0.06, x, moved)                 # prepared on the new set-points
    assert all(lv.prepared for lv in again.levels)
    grid = mpc._grid(0.08, moved)
    assert grid.same_setpoints(Grid.build(0.08 + 1e-16, grid.h, grid.N, moved, problem.hierarchy.names))
    assert not grid.same_setpoints(Grid.build(0.08, grid.h, grid.N, refs, problem.hierarchy.names))


def test_a_failed_prepared_qp_is_redone_by_the_sqp_and_counted(monkeypatch):
    problem = load_problem("cart-arm", {"duration": 1.0})
    mpc = problem.controller("mpc", mode="rti")
    refs = problem.references()
    first = mpc.step(0.0, np.concatenate([problem.scenario.q0, problem.scenario.dq0]), refs)
    monkeypatch.setattr(CondensedLevelQP, "solve_prepared",
                        lambda self, *a, **k: failed("solver_error", 0.0, "injected"))
    x1 = problem.system.check_state(np.concatenate([problem.scenario.q0, problem.scenario.dq0]) + 1e-3)
    res = mpc.step(0.02, x1, refs)
    assert first.fallback is None and res.fallback is None
    assert all(not lv.prepared and lv.qp_failures == 1 and lv.status.usable for lv in res.levels)


def test_the_command_records_latency_and_prepared_levels(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "cart-arm", "--controller", "mpc", "--mode", "rti", "--duration", "0.2", "--out", str(out),
                 "--progress", "none"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["prepared_levels"] == 2 * (summary["steps"] - 1)
    assert set(summary["latency"]) == set(summary["timing"])
    assert summary["latency"]["median_s"] < summary["timing"]["median_s"]


def test_without_the_dense_path_every_step_runs_the_sqp_and_says_so(caplog):
    problem = load_problem("cart-arm", {"duration": 0.1})
    with caplog.at_level("WARNING", logger="lexmpc"):
        mpc = problem.controller("mpc", mode="rti", solver="CLARABEL")
    assert "dense path" in caplog.text
    log = problem.simulate(mpc, progress=False)
    assert log.prepared_levels == 0 and log.fallbacks == 0
    assert all(lv.qp_failures == 0 and lv.status.usable for r in log.results for lv in r.levels)
