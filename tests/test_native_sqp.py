"""The codegen mode's level SQP compiled whole (lexmpc/controllers/mpc/native_sqp.py, level_sqp.c): the same
maths as the realtime mode's Python SQP on the condensed QP, so the two agree to rounding at a step and
over a short closed loop; the first-step rows stay exact; a failed QP, bad data or a spent time budget end
a level cleanly; a configuration it does not take runs the Python SQP and says why."""

import numpy as np
import pytest

from lexmpc import load_problem
from lexmpc.controllers.base import Status
from lexmpc.controllers.mpc.controller import LexMPC
from lexmpc.controllers.rows import FirstStepRows
from lexmpc.exceptions import SpecError
from lexmpc.experiments.bench import row_violations

pytest.importorskip("casadi", reason="the compiled SQP needs the optional extra lexmpc[fast]")


def controllers(problem, **kw):
    made = {mode: LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode=mode, **kw)
            for mode in ("codegen", "realtime")}
    if made["codegen"].level_sqp != "c":
        pytest.skip(f"the compiled SQP is unavailable here: {made['codegen'].level_sqp_reason}")
    return made["codegen"], made["realtime"]


@pytest.fixture(scope="module")
def cart_arm():
    return load_problem("cart-arm", {"duration": 1.0})


def test_the_codegen_mode_compiles_each_level_sqp_and_says_so(cart_arm):
    native, _ = controllers(cart_arm)
    info = native.info()
    assert info["level_sqp"] == "c" and info["level_sqp_reason"] == ""
    assert info["qp_solver"] == "DAQP" and info["qp_path"] == "compiled" and info["condensed"]
    assert all(level.native is not None for level in native.levels)


@pytest.mark.parametrize("rate_weight", [0.0, 0.01])
def test_a_step_equals_the_python_sqps_to_rounding(cart_arm, rate_weight):
    """From the same state and no memory both run the same iterations on the same QPs."""
    native, python = controllers(cart_arm, rate_weight=rate_weight)
    x0, refs = cart_arm.x0, cart_arm.references()
    for t in (0.0, 0.02):
        a, b = native.step(t, x0, refs), python.step(t, x0, refs)
        assert np.max(np.abs(a.u - b.u)) <= 1e-9 * (1.0 + np.max(np.abs(b.u)))
        for la, lb in zip(a.levels, b.levels):
            assert la.status == lb.status and la.iterations == lb.iterations
            assert la.restored_alpha == lb.restored_alpha
            np.testing.assert_allclose(la.step_norms, lb.step_norms, rtol=1e-7, atol=1e-10)
            np.testing.assert_allclose(la.merits, lb.merits, rtol=1e-9)


def test_stepped_on_the_python_sqps_closed_loop_it_gives_its_inputs(cart_arm):
    """On every state of the realtime mode's 1 s closed loop (each controller with its own memory)."""
    native, python = controllers(cart_arm, rate_weight=0.01)
    log = cart_arm.simulate(python, progress=False)
    worst = 0.0
    for t, x, u in zip(log.t, log.x, log.u):
        worst = max(worst, float(np.max(np.abs(native.step(float(t), x, cart_arm.references()).u - u))))
    assert worst <= 1e-7


def test_its_closed_loop_keeps_the_rows_exact_and_matches_the_python_sqps(cart_arm):
    native, python = controllers(cart_arm)
    a, b = cart_arm.simulate(native, progress=False), cart_arm.simulate(python, progress=False)
    assert a.fallbacks == 0 and a.failures == 0
    rows = row_violations(cart_arm, a)
    assert rows["clf_rows"] <= 1e-9 and rows["priority_rows"] <= 1e-9
    assert np.max(np.abs(np.asarray(a.u) - np.asarray(b.u))) <= 1e-6


def _patched_rows(monkeypatch, level, make):
    real = level.rows
    monkeypatch.setattr(level, "rows", lambda ts, u_above: make(real(ts, u_above)))


def test_an_infeasible_level_qp_falls_back_and_names_daqps_status(cart_arm, monkeypatch):
    native, _ = controllers(cart_arm)
    p, level = next((i, lv) for i, lv in enumerate(native.levels) if lv.n_hard_rows >= 2)

    def impossible(r):                    # u_0[0] <= -1 and u_0[0] >= 1
        Gh = np.zeros_like(r.Gh)
        Gh[0, 0], Gh[1, 0] = 1.0, -1.0
        return FirstStepRows(Gh, np.full_like(r.hh, -1.0), r.Gs, r.hs)

    _patched_rows(monkeypatch, level, impossible)
    result = native.step(0.0, cart_arm.x0, cart_arm.references())
    report = result.levels[p]
    assert report.status == Status.SOLVER_FAILED and report.solver_status == "infeasible"
    assert report.qp_failures == 1 and result.fallback is not None and np.all(np.isfinite(result.u))


def test_non_finite_rows_are_refused_as_bad_data_without_a_crash(cart_arm, monkeypatch):
    native, _ = controllers(cart_arm)
    _patched_rows(monkeypatch, native.levels[0], lambda r: FirstStepRows(r.Gh, np.full_like(r.hh, np.nan), r.Gs, r.hs))
    result = native.step(0.0, cart_arm.x0, cart_arm.references())
    first = result.levels[0]
    assert first.status == Status.SOLVER_FAILED and first.solver_status == "bad_data"
    assert result.fallback is not None and np.all(np.isfinite(result.u))


def test_a_spent_budget_stops_after_the_first_iteration(cart_arm):
    """No iteration after a level's first starts once the budget is spent; the iterate is used."""
    native = LexMPC(cart_arm.system, cart_arm.hierarchy, input_weight=cart_arm.params["phi"], mode="codegen",
                    deadline=1e-9)
    if native.level_sqp != "c":
        pytest.skip(native.level_sqp_reason)
    log = cart_arm.simulate(native, progress=False)
    statuses = {lv.status for r in log.results for lv in r.levels}
    assert statuses <= {Status.DEADLINE, Status.SKIPPED, Status.CONVERGED, Status.WARM_START}
    assert Status.DEADLINE in statuses or Status.SKIPPED in statuses
    assert all(lv.iterations <= 1 for r in log.results for lv in r.levels)
    assert log.failures == 0 and row_violations(cart_arm, log)["clf_rows"] <= 1e-9


def test_with_rate_bounds_it_gives_the_python_sqps_closed_loop_within_the_bounds(cart_arm):
    """The rate bounds bind (the first step's box from u_prev and the rows along the horizon)."""
    native, python = controllers(cart_arm, rate_weight=0.01, rate_max=20.0)
    a, b = cart_arm.simulate(native, progress=False), cart_arm.simulate(python, progress=False)
    assert a.fallbacks == 0 and a.failures == 0
    assert np.max(np.abs(np.asarray(a.u) - np.asarray(b.u))) <= 1e-6
    steps = np.abs(np.diff(np.asarray(a.u), axis=0))
    assert np.max(steps) <= 20.0 * a.dt * (1 + 1e-9)
    assert np.isclose(np.max(steps), 20.0 * a.dt, rtol=1e-6)          # they bind
    rows = row_violations(cart_arm, a)
    assert rows["clf_rows"] <= 1e-9 and rows["priority_rows"] <= 1e-9


@pytest.mark.parametrize(("kw", "why"), [
    ({"compiled": False}, "the model numerics are not compiled"),
])
def test_what_it_does_not_take_runs_the_python_sqp_and_says_why(cart_arm, kw, why):
    pytest.importorskip("cvxpygen", reason="the codegen mode's other path needs lexmpc[codegen]")
    mpc = LexMPC(cart_arm.system, cart_arm.hierarchy, mode="codegen", **kw)
    assert mpc.level_sqp == "python" and why in mpc.level_sqp_reason
    assert mpc.info()["qp_path"] == "codegen" and all(level.native is None for level in mpc.levels)


def test_naming_daqp_asks_for_the_compiled_sqp(cart_arm):
    mpc = LexMPC(cart_arm.system, cart_arm.hierarchy, mode="codegen", solver="daqp")
    if mpc.level_sqp != "c":
        pytest.skip(mpc.level_sqp_reason)
    assert mpc.info()["qp_solver"] == "DAQP"
    with pytest.raises(SpecError, match="solver: DAQP in the codegen mode is its compiled SQP, unavailable"):
        LexMPC(cart_arm.system, cart_arm.hierarchy, mode="codegen", solver="DAQP", compiled=False)


def test_naming_osqp_keeps_the_cvxpygen_solvers(cart_arm):
    pytest.importorskip("cvxpygen", reason="the codegen mode's other path needs lexmpc[codegen]")
    mpc = LexMPC(cart_arm.system, cart_arm.hierarchy, mode="codegen", solver="OSQP")
    assert mpc.level_sqp == "python" and mpc.level_sqp_reason == "" and mpc.info()["qp_path"] == "codegen"


def test_the_teaching_planar_arm_agrees_too():
    problem = load_problem("planar-arm", {"duration": 0.5})
    native, python = controllers(problem)
    a, b = problem.simulate(native, progress=False), problem.simulate(python, progress=False)
    assert a.fallbacks == 0
    assert np.max(np.abs(np.asarray(a.u) - np.asarray(b.u))) <= 1e-6


def test_the_reasons_it_gives_for_what_it_cannot_take(cart_arm, monkeypatch):
    from lexmpc.controllers.mpc import native_sqp

    native, _ = controllers(cart_arm)
    compiled = native.compiled
    inputs = native.N * cart_arm.system.nu
    assert native_sqp.native_reason(compiled, inputs, None, None) == ""
    assert "above the condensed QP" in native_sqp.native_reason(compiled, 10_000, None, None)
    assert "not compiled" in native_sqp.native_reason(None, inputs, None, None)
    sizes = dict(compiled.function_sizes)
    monkeypatch.setitem(compiled.function_sizes, "rollout", ((1,), (1,)))
    assert "other sizes" in native_sqp.native_reason(compiled, inputs, None, None)
    monkeypatch.setattr(compiled, "function_sizes", sizes)
    monkeypatch.setattr(compiled, "backend", "vm")
    assert "virtual machine" in native_sqp.native_reason(compiled, inputs, None, None)
    monkeypatch.setattr(compiled, "backend", "c")
    monkeypatch.setattr(native_sqp, "daqp_location", lambda: None)
    assert "no DAQP" in native_sqp.native_reason(compiled, inputs, None, None)
    monkeypatch.setattr(native_sqp, "compiler", lambda: None)
    assert "no C compiler" in native_sqp.native_reason(compiled, inputs, None, None)


def test_the_compiled_sqp_is_built_once_and_then_loaded_from_the_cache(tmp_path, monkeypatch):
    import subprocess

    from lexmpc.controllers.mpc.native_sqp import SOURCE, daqp_location
    from lexmpc.model.compiled import compile_source

    where = daqp_location()
    if where is None:
        pytest.skip("the casadi wheel has no DAQP library")
    monkeypatch.setenv("LEXMPC_CACHE", str(tmp_path))
    link = (f"-L{where[1]}", "-ldaqp", f"-Wl,-rpath,{where[1]}")
    header = tmp_path / "api.h"
    header.write_text("/* one version of a header */")
    first = compile_source(SOURCE, "level_sqp", (where[0],), link, depends=(header,))
    assert first.is_file() and first.parent.parent == tmp_path

    def no_compiler(*args, **kwargs):
        raise AssertionError("compiled again")

    monkeypatch.setattr(subprocess, "run", no_compiler)
    assert compile_source(SOURCE, "level_sqp", (where[0],), link, depends=(header,)) == first
    header.write_text("/* another */")                 # another version of what it is built against
    with pytest.raises(AssertionError, match="compiled again"):
        compile_source(SOURCE, "level_sqp", (where[0],), link, depends=(header,))


@pytest.mark.slow
def test_on_the_panda_a_step_equals_the_python_sqps_to_rounding():
    """The Panda's compiled blocks (its model functions call SX blocks), with its input-rate term."""
    pytest.importorskip("pinocchio", reason="the Panda needs the optional extra lexmpc[pin]")
    problem = load_problem("panda", {"duration": 0.2})
    native, python = controllers(problem, rate_weight=problem.params.get("rate_weight", 0.0))
    x0, refs = problem.x0, problem.references()
    for t in (0.0, 0.02, 0.04):
        a, b = native.step(t, x0, refs), python.step(t, x0, refs)
        assert np.max(np.abs(a.u - b.u)) <= 1e-8 * (1.0 + np.max(np.abs(b.u)))
        assert [lv.status for lv in a.levels] == [lv.status for lv in b.levels]
