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
from lexmpc.model.compiled import compiler
from lexmpc.runs import summarize

pytest.importorskip("casadi", reason="the compiled SQP needs the optional extra lexmpc[fast]")


def controllers(problem, **kw):
    made = {mode: LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode=mode,
                         compiled_sqp=None if mode == "codegen" else False, **kw) for mode in ("codegen", "realtime")}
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


@pytest.mark.parametrize("p", [0.1, 0.5, 1.0])
def test_faults_in_its_qps_are_survived_and_counted(p, monkeypatch):
    """Every (1/p)-th level gets NaN rows or a row no input within U meets, in turn: DAQP's
    infeasibility or bad data, each a counted failure with its fallback; the loop completes within U."""
    problem = load_problem("cart-arm", ["u_max=12"])
    native, _ = controllers(problem)
    period, calls, injected = round(1 / p), [0], [0]

    def faulty(r):
        calls[0] += 1
        if calls[0] % period:
            return r
        injected[0] += 1
        if injected[0] % 2:
            return FirstStepRows(r.Gh, np.full_like(r.hh, np.nan), r.Gs, r.hs)
        Gh, hh = np.zeros_like(r.Gh), np.zeros_like(r.hh)
        Gh[0, 0], hh[0] = 1.0, 2.0 * problem.system.u_min[0]      # u_0[0] <= 2 u_min, below its bound
        return FirstStepRows(Gh, hh, r.Gs, r.hs)

    for level in native.levels:
        if level.warm_filter is None:
            _patched_rows(monkeypatch, level, faulty)
    log = problem.simulate(native, duration=0.3, progress="none")
    assert len(log.t) == 15 and not log.diverged and np.all(np.isfinite(log.u))
    assert np.all(np.abs(log.u) <= problem.system.u_max)
    statuses = [lv.solver_status for r in log.results for lv in r.levels if lv.qp_failures]
    assert injected[0] > 0 and len(statuses) == injected[0]
    assert set(statuses) <= {"bad_data", "infeasible"} and ("infeasible" in statuses or injected[0] == 1)
    assert summarize(problem, log)["solver_failures"]["total"] == injected[0]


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



@pytest.mark.parametrize("factorization", ["riccati", "dense"])
def test_with_joint_limits_it_gives_the_python_sqps_inputs_and_keeps_the_limits(factorization):
    """Velocity limits that bind along the horizon (S x_k <= b in the QP, the barrier rows at x(t)
    among the hard rows): on every state of the Python SQP's closed loop the compiled SQP gives its
    input, and the limits hold. Every QP is answered on a working set of rows: the barrier rows at x(t)
    and the velocity-limit rows of stage 1 are parallel (both +-e_i^T M^-1 in u_0), and the factor of the
    set's Gram matrix (or its QR) takes a member that depends on those before it as bounds only."""
    problem = load_problem("point-mass", {"dq_max": [0.3, 0.3], "duration": 1.0})

    def mpc(compiled_sqp):
        return LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime",
                      rate_weight=problem.params.get("rate_weight", 0.0), barriers=problem.barriers,
                      compiled_sqp=compiled_sqp, qp_factorization=factorization)

    native, python = mpc(None), mpc(False)
    if native.level_sqp != "c":
        pytest.skip(f"the compiled SQP is unavailable here: {native.level_sqp_reason}")
    log = problem.simulate(python, progress=False)
    assert log.fallbacks == 0 and np.max(np.abs(log.x[:, 2:])) > 0.29        # the limits bind
    worst, on_rows, whole = 0.0, 0, 0
    for t, x, u in zip(log.t, log.x, log.u):
        res = native.step(float(t), x, problem.references())
        worst = max(worst, float(np.max(np.abs(res.u - u))))
        for level in native.levels:
            assert level.native is not None
            on_rows, whole = on_rows + level.native.qp_counts[0], whole + level.native.qp_counts[1]
    assert worst <= 1e-9
    assert on_rows > 0 and whole == 0
    run = problem.simulate(native, progress=False)
    assert run.fallbacks == 0 and np.max(np.abs(run.x[:, 2:])) <= 0.3 + 1e-6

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


@pytest.mark.parametrize("factorization", ["riccati", "dense"])
def test_with_binding_input_bounds_its_working_set_gives_the_python_sqps_inputs(factorization):
    """u_max = 6 binds along the horizon: the QPs on a working set of rows add the bounds they break and
    give the Python SQP's inputs, both stepped cold on the states of its closed loop (with their own
    memories, a line search that stalls in one and not the other parts them). On these saturated states a
    level QP amplifies rounding: 1e-13 in level 1 is 2e-8 in level 2's step. Almost none is left to DAQP
    whole: here one of 80 with the dense factorization, whose working set took a member nearly dependent
    on the others as bounds only, so that its answer broke that member's bound u >= -6 by 1.4e-8
    (ws_kkt_holds in level_sqp.c); the Riccati path answers all 80 on a working set, one of them
    condensed first."""
    problem = load_problem("cart-arm", ["u_max=6", "duration=0.4"])
    native, python = controllers(problem, qp_factorization=factorization)
    log = problem.simulate(python, progress=False)
    assert np.max(np.abs(log.u)) >= 6.0 - 1e-9
    worst, counts = 0.0, np.zeros(2, int)
    for t, x in zip(log.t, log.x):
        native.reset()
        python.reset()
        a, b = native.step(float(t), x, problem.references()), python.step(float(t), x, problem.references())
        worst = max(worst, float(np.max(np.abs(a.u - b.u))))
        counts += np.sum([level.native.qp_counts for level in native.levels], axis=0)
    assert worst <= 1e-6 and counts[0] > 0 and 20 * counts[1] <= counts.sum()


def test_its_working_set_takes_rows_that_depend_on_its_other_members():
    """Random QPs whose rows repeat other rows (a multiple of a row, a row along a bound's normal e_i):
    where a row and the one it repeats are both in the working set, the factor takes the second as
    bounds only. Every QP is answered on the working set, with the z of DAQP on the whole QP (the
    multipliers of parallel active rows are not unique: theirs meet the KKT conditions instead)."""
    from lexmpc.controllers.mpc.native_sqp import daqp_location
    if compiler() is None or daqp_location() is None:
        pytest.skip("no C compiler, or a casadi wheel without DAQP")
    rng = np.random.default_rng(5)
    n, m, nr = 40, 40, 6
    solve, free = _qp_solver(n, m, nr, 0)
    dependent = 0
    try:
        for trial in range(100):
            A = rng.standard_normal((n, n))
            H = A @ A.T / (2 * n) + np.eye(n)
            q = rng.standard_normal(n) * (0.5 + trial / 50)     # up to about 25 of the 40 bounds bind
            C = rng.standard_normal((nr, n))
            C[1] = 3.0 * C[0]                           # the same half-space as row 0, scaled
            C[2] = np.eye(n)[trial % n]                 # the normal of z_i's bound
            lo = np.concatenate([np.full(m, -1.0), np.full(nr, -np.inf)])
            hi = np.concatenate([np.full(m, 1.0), rng.uniform(0.2, 1.0, nr)])
            hi[m + 1] = 3.0 * hi[m]                     # row 1 binds with row 0
            hi[m + 2] = 1.0                             # row 2 binds with z_i <= 1
            flag_w, z_w, _ = solve(H, q, C, lo, hi, True)
            flag_r, z_r, lam_r = solve(H, q, C, lo, hi, False)
            assert flag_w == 1 and flag_r == 1
            np.testing.assert_allclose(z_r, z_w, atol=1e-9)
            # KKT: H z + q + lam_bounds + C^T lam_rows = 0 with the signs of the active sides
            residual = H @ z_r + q + lam_r[:m] + C.T @ lam_r[m:]
            assert np.max(np.abs(residual)) <= 1e-8 * (1 + np.max(np.abs(q)))
            active = np.abs(C[:2] @ z_r - hi[m:m + 2]) <= 1e-9
            dependent += bool(active.all()) + bool(abs(z_r[trial % n] - 1.0) <= 1e-9
                                                  and abs(C[2] @ z_r - 1.0) <= 1e-9)
    finally:
        free()
    assert dependent >= 20                              # both of a pair active, often


def test_an_answer_that_takes_a_nearly_dependent_row_as_dependent_is_left_to_the_whole_qp():
    """Row 1 is 3 times row 0 plus 1e-7 of a random direction: its column is left with about 1e-14 of its
    squared length, below the threshold, and is taken as dependent, its bound held on its coordinate on
    row 0. Where both bind, the answer on the working set breaks row 1's bound by far more than DAQP's
    tolerance: ws_kkt_holds leaves that QP to DAQP on the whole QP, and every answer the working set
    gives meets every row to 10 primal_tol."""
    from lexmpc.controllers.mpc.native_sqp import daqp_location
    if compiler() is None or daqp_location() is None:
        pytest.skip("no C compiler, or a casadi wheel without DAQP")
    rng = np.random.default_rng(7)
    n, m, nr = 30, 30, 4
    solve, free = _qp_solver(n, m, nr, 0)
    left, answered = 0, 0
    try:
        for _ in range(60):
            A = rng.standard_normal((n, n))
            H = A @ A.T / (2 * n) + np.eye(n)
            q = rng.standard_normal(n) * 3.0
            C = rng.standard_normal((nr, n))
            C[1] = 3.0 * C[0] + 1e-7 * rng.standard_normal(n)
            lo = np.concatenate([np.full(m, -10.0), np.full(nr, -np.inf)])
            hi = np.concatenate([np.full(m, 10.0), rng.uniform(0.2, 1.0, nr)])
            hi[m + 1] = 3.0 * hi[m] - 1e-3                   # row 1 binds just before row 0
            flag_w, z_w, _ = solve(H, q, C, lo, hi, True)
            flag_r, z_r, _ = solve(H, q, C, lo, hi, False)
            assert flag_w == 1
            if flag_r == 0:
                left += 1
                continue
            answered += 1
            assert np.all(C @ z_r <= hi[m:] + 1e-9 * (1 + np.abs(hi[m:])))
            np.testing.assert_allclose(z_r, z_w, atol=1e-7)
    finally:
        free()
    assert left >= 1 and answered >= 1


def _qp_solver(n, m, nr, always):
    """level_sqp.c's QP alone (lexmpc_qp_new / lexmpc_qp_solve), as a function of the QP's data."""
    import ctypes

    from lexmpc.controllers.mpc import native_sqp
    lib = native_sqp._library()
    lib.lexmpc_qp_new.restype = ctypes.c_void_p
    lib.lexmpc_qp_new.argtypes = [ctypes.c_int] * 4 + [ctypes.c_double]
    lib.lexmpc_qp_solve.restype = ctypes.c_int
    lib.lexmpc_qp_solve.argtypes = [ctypes.c_void_p] * 6 + [ctypes.c_int] + [ctypes.c_void_p] * 2
    handle = lib.lexmpc_qp_new(n, m, nr, always, 1e-10)

    def solve(H, q, C, lo, hi, whole):
        z, lam = np.zeros(n), np.zeros(m + nr)
        data = [np.ascontiguousarray(a, float) for a in (H, q, C, lo, hi)]
        flag = lib.lexmpc_qp_solve(handle, *(a.ctypes.data for a in data), int(whole), z.ctypes.data,
                                   lam.ctypes.data)
        return flag, z, lam
    return solve, lambda: lib.lexmpc_sqp_free(ctypes.c_void_p(handle))


def test_its_qp_on_a_working_set_of_rows_equals_daqp_on_the_whole_qp():
    """Random strictly convex QPs of the level QPs' shape (76 variables, 75 bounded, 6 rows of which 5
    start the working set, the sixth a two-sided row), from no bound binding to 60-odd of 75: the working set
    answers each, with DAQP's z and multipliers on the whole QP (however many rows its extensions take
    at once, it stays within its cap of n rows more than it starts with); an infeasible QP it leaves
    to DAQP whole, which names it so."""
    from lexmpc.controllers.mpc.native_sqp import daqp_location
    if compiler() is None or daqp_location() is None:
        pytest.skip("no C compiler, or a casadi wheel without DAQP")
    rng = np.random.default_rng(3)
    n, m, nr = 76, 75, 6
    solve, free = _qp_solver(n, m, nr, 5)
    answered = whole = 0
    binding = []
    try:
        for trial in range(200):
            A = rng.standard_normal((n, n))
            H = A @ A.T / (2 * n) + np.eye(n)
            q = rng.standard_normal(n) * 0.02 * (1 + 2 * trial)     # larger q: more bounds bind (0 to 68 of 75)
            C = rng.standard_normal((nr, n))
            lo = np.concatenate([np.full(m, -1.0), np.full(nr, -np.inf)])
            hi = np.concatenate([np.full(m, 1.0), rng.uniform(0.5, 2.0, nr)])
            lo[-1] = -hi[-1]
            flag_w, z_w, lam_w = solve(H, q, C, lo, hi, True)
            flag_r, z_r, lam_r = solve(H, q, C, lo, hi, False)
            assert flag_w == 1
            binding.append(int(np.sum(np.abs(np.abs(z_w[:m]) - 1.0) < 1e-9)))
            if flag_r == 0:                      # left to DAQP on the whole QP
                whole += 1
                continue
            answered += 1
            assert flag_r == 1
            np.testing.assert_allclose(z_r, z_w, atol=1e-9)
            np.testing.assert_allclose(lam_r, lam_w, atol=1e-8 * (1 + np.max(np.abs(lam_w))))
        C[1] = -C[0]                             # rows 0 and 1 contradict: infeasible, named so by DAQP whole
        hi[m + 1] = -hi[m] - 1.0
        assert solve(H, q, C, lo, hi, False)[0] == 0 and solve(H, q, C, lo, hi, True)[0] == -1
    finally:
        free()
    assert answered == 200 and whole == 0
    assert min(binding) == 0 and max(binding) >= 60


def test_the_realtime_mode_runs_it_by_default_and_compiled_sqp_chooses(cart_arm):
    """The realtime mode compiles its loop where it can; compiled_sqp=False keeps the Python loop, True asks
    for it in another mode (the default mode's loop is the same, with its own iterations and tolerance)."""
    def mpc(**kw):
        return LexMPC(cart_arm.system, cart_arm.hierarchy, input_weight=cart_arm.params["phi"], **kw)

    realtime = mpc(mode="realtime")
    if realtime.level_sqp != "c":
        pytest.skip(realtime.level_sqp_reason)
    assert realtime.info()["qp_path"] == "compiled" and realtime.level_sqp_reason == ""
    assert mpc(mode="realtime", compiled_sqp=False).level_sqp == "python"
    assert mpc(mode="default").level_sqp == "python"
    fast, slow = mpc(mode="default", compiled_sqp=True), mpc(mode="default")
    assert fast.level_sqp == "c" and fast.sqp.max_iter == 10
    a, b = fast.step(0.0, cart_arm.x0, cart_arm.references()), slow.step(0.0, cart_arm.x0, cart_arm.references())
    assert np.max(np.abs(a.u - b.u)) <= 1e-9 * (1.0 + np.max(np.abs(b.u)))
    assert [lv.iterations for lv in a.levels] == [lv.iterations for lv in b.levels]
    osqp = mpc(mode="realtime", solver="OSQP")          # a QP the compiled loop does not solve: Python, said why
    assert osqp.level_sqp == "python" and "OSQP" in osqp.level_sqp_reason


@pytest.mark.parametrize(("kw", "why"), [
    ({"mode": "rti", "compiled_sqp": True}, "the rti mode has its own loop"),
    ({"mode": "reference", "compiled_sqp": True}, "sparse QP"),
    ({"mode": "realtime", "solver": "OSQP", "compiled_sqp": True}, "solved by OSQP"),
    ({"mode": "realtime", "settings": {"primal_tol": 1e-9}, "compiled_sqp": True}, "QP settings were given"),
    ({"mode": "realtime", "compiled_sqp": "yes"}, "must be true or false"),
])
def test_asking_for_it_where_it_cannot_run_names_compiled_sqp(cart_arm, kw, why):
    with pytest.raises(SpecError, match="compiled_sqp") as err:
        LexMPC(cart_arm.system, cart_arm.hierarchy, **kw)
    assert why in str(err.value)


def test_the_command_line_chooses_the_loop_and_the_summary_says_which(tmp_path):
    import json

    from lexmpc.cli.main import main
    for flag, expect in (("--compiled-sqp", "c"), ("--no-compiled-sqp", "python")):
        out = tmp_path / flag
        assert main(["run", "cart-arm", "--controller", "mpc", "--mode", "realtime", flag, "--duration", "0.06",
                     "--out", str(out), "--quiet"]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["controller_info"]["level_sqp"] == expect
        assert summary["controller_settings"]["compiled_sqp"] is (expect == "c")


def test_the_teaching_planar_arm_agrees_too():
    """Stepped on the same states (the compiled loop's closed loop), the two loops give the same input
    to 1e-8 at every step; two closed loops run apart would also measure how the loop amplifies rounding
    (2.5e-5 over these 0.5 s, from 2e-10 at the same states)."""
    from lexmpc.experiments.bench import Interleaved
    problem = load_problem("planar-arm", {"duration": 0.5})
    native, python = controllers(problem)
    both = Interleaved(native, python)
    log = problem.simulate(both, progress=False)
    assert log.fallbacks == 0 and len(both.differences) == len(log.t)
    assert both.difference <= 1e-8


def test_the_reasons_it_gives_for_what_it_cannot_take(cart_arm, monkeypatch):
    from lexmpc.controllers.mpc import native_sqp

    native, _ = controllers(cart_arm)
    compiled = native.compiled
    inputs = native.N * cart_arm.system.nu
    assert native_sqp.native_reason(compiled, inputs) == ""
    assert "above the condensed QP" in native_sqp.native_reason(compiled, 10_000)
    assert "not compiled" in native_sqp.native_reason(None, inputs)
    sizes = dict(compiled.function_sizes)
    monkeypatch.setitem(compiled.function_sizes, "rollout", ((1,), (1,)))
    assert "other sizes" in native_sqp.native_reason(compiled, inputs)
    monkeypatch.setattr(compiled, "function_sizes", sizes)
    monkeypatch.setattr(compiled, "backend", "vm")
    assert "virtual machine" in native_sqp.native_reason(compiled, inputs)
    monkeypatch.setattr(compiled, "backend", "c")
    monkeypatch.setattr(native_sqp, "daqp_location", lambda: None)
    assert "no DAQP" in native_sqp.native_reason(compiled, inputs)
    monkeypatch.setattr(native_sqp, "compiler", lambda: None)
    assert "no C compiler" in native_sqp.native_reason(compiled, inputs)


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


def _factorized(problem, factorization, N=25, **kw):
    mpc = LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], mode="realtime",
                 horizon=0.02 * N, intervals=N, qp_factorization=factorization, **kw)
    if mpc.level_sqp != "c":
        pytest.skip(f"the compiled SQP is unavailable here: {mpc.level_sqp_reason}")
    return mpc


@pytest.mark.parametrize("N", [25, 50])
def test_the_riccati_factorization_gives_the_dense_ones_steps(N):
    """The QP factored along the horizon (structured_qp: a Riccati recursion, H never formed) and the
    condensed dense Hessian's Cholesky are the same QP: the dense-factored SQP stepped on the states of
    the Riccati-factored one's closed loop (each with its own memory) gives its inputs to rounding, the
    working set answering in both."""
    problem = load_problem("cart-arm", {"duration": 0.6})
    riccati, dense = _factorized(problem, "riccati", N), _factorized(problem, "dense", N)
    assert riccati.info()["qp_factorization"] == "riccati" and dense.info()["qp_factorization"] == "dense"
    assert all(lv.native.structured for lv in riccati.levels) and not any(lv.native.structured for lv in dense.levels)
    log = problem.simulate(riccati, progress=False)
    worst, counts = 0.0, np.zeros(2, int)
    for t, x, u in zip(log.t, log.x, log.u):
        worst = max(worst, float(np.max(np.abs(dense.step(float(t), x, problem.references()).u - u))))
        counts += np.sum([level.native.qp_counts for level in riccati.levels], axis=0)
    assert worst <= 1e-8 and log.fallbacks == 0 and counts[0] > 0
    rows = row_violations(problem, log)
    assert rows["clf_rows"] <= 1e-9 and rows["priority_rows"] <= 1e-9


@pytest.mark.parametrize("rates", [{"rate_weight": 0.01}, {"rate_weight": 0.01, "rate_max": 40.0}])
def test_with_input_rates_the_riccati_factorization_gives_the_dense_ones_steps(cart_arm, rates):
    """The rate cost couples u_k and u_{k+1}: the Riccati recursion runs on the state augmented by the
    previous input; the rate bounds are rows of the working set."""
    riccati, dense = _factorized(cart_arm, "riccati", **rates), _factorized(cart_arm, "dense", **rates)
    assert riccati.info()["qp_factorization"] == "riccati"
    log = cart_arm.simulate(riccati, progress=False)
    worst = max(float(np.max(np.abs(dense.step(float(t), x, cart_arm.references()).u - u)))
                for t, x, u in zip(log.t, log.x, log.u))
    assert worst <= 1e-8 and log.fallbacks == 0


def test_a_factorization_it_does_not_know_is_refused(cart_arm):
    with pytest.raises(SpecError, match="qp_factorization"):
        LexMPC(cart_arm.system, cart_arm.hierarchy, mode="realtime", qp_factorization="lu")


def test_on_the_panda_the_riccati_factorization_gives_the_dense_ones_steps():
    """nx = 14, nu = 7, with its input-rate term (the Riccati state augmented to 21)."""
    pytest.importorskip("pinocchio", reason="the Panda needs the optional extra lexmpc[pin]")
    problem = load_problem("panda", {"duration": 0.2})
    riccati, dense = (_factorized(problem, f, rate_weight=problem.params.get("rate_weight", 0.01))
                      for f in ("riccati", "dense"))
    x0, refs = problem.x0, problem.references()
    for t in (0.0, 0.02, 0.04):
        a, b = riccati.step(t, x0, refs), dense.step(t, x0, refs)
        assert np.max(np.abs(a.u - b.u)) <= 1e-8 * (1.0 + np.max(np.abs(b.u)))
        assert [lv.status for lv in a.levels] == [lv.status for lv in b.levels]


def test_on_the_panda_beyond_its_joint_limits_the_riccati_working_set_gives_the_dense_ones_steps():
    """States beyond the URDF's limits (q, dq of x(0) moved by up to 1): level 1's first QP puts some 80
    limit rows in the working set, 10 of them dependent on the others while others are only nearly so
    (its Gram matrix's eigenvalues: 10 below 2e-15 of the largest, the next at 9e-10). Its factor
    squares their condition: an exactly dependent member came out with a pivot of rounding and the QP
    answered was another (7.1 N m from the dense path's input at the first state here). Where the answer breaks
    the KKT conditions of the working set's QP the QP is condensed and answered on the dense path's
    working set, a QR of the columns, which does not square their condition: no QP goes to DAQP whole."""
    pytest.importorskip("pinocchio", reason="the Panda needs the optional extra lexmpc[pin]")
    problem = load_problem("panda", {"duration": 0.2})
    riccati, dense = (_factorized(problem, f, rate_weight=problem.params.get("rate_weight", 0.01),
                                  barriers=problem.barriers) for f in ("riccati", "dense"))
    rng = np.random.default_rng(0)
    states = [problem.x0 + rng.uniform(-1.0, 1.0, problem.x0.size) for _ in range(54)]
    whole, condensed = 0, 0
    for x in (states[53], states[0]):                   # the one that parted them, and one that did not
        riccati.reset()
        dense.reset()
        a, b = riccati.step(0.0, x, problem.references()), dense.step(0.0, x, problem.references())
        assert a.fallback is None and b.fallback is None
        assert np.max(np.abs(a.u - b.u)) <= 1e-8 * (1.0 + np.max(np.abs(b.u)))
        whole += sum(level.native.qp_counts[1] for level in riccati.levels)
        condensed += sum(level.native.qp_condensed for level in riccati.levels)
        assert all(level.native.qp_counts[1] == 0 and level.native.qp_condensed == 0 for level in dense.levels)
    assert condensed >= 1 and whole == 0


@pytest.mark.parametrize("name", ["libdaqp.so", "libdaqp.dylib"])
def test_daqp_is_found_under_the_names_the_casadi_wheels_give_it(tmp_path, monkeypatch, name):
    """A casadi folder with DAQP's headers and its library as Linux's or macOS's wheel names it; without
    the library, or without casadi, there is no DAQP to link."""
    import sys
    import types

    from lexmpc.controllers.mpc.native_sqp import daqp_location
    (tmp_path / "include" / "daqp").mkdir(parents=True)
    (tmp_path / "include" / "daqp" / "api.h").write_text("/* DAQP */")
    fake = types.ModuleType("casadi")
    fake.__file__ = str(tmp_path / "__init__.py")
    monkeypatch.setitem(sys.modules, "casadi", fake)
    assert daqp_location() is None
    (tmp_path / name).write_bytes(b"")
    assert daqp_location() == (tmp_path / "include" / "daqp", tmp_path)
