"""The condensed level QP (lexmpc/controllers/mpc/condensed_qp.py): on level QPs of real closed loops of
the case study it gives the sparse LevelQP's solution and terminal multipliers (DAQP and PROXQP on
the dense path, CLARABEL on its CVXPY form), its first-step rows hold exactly, a failure is a failed
outcome, the realtime mode's closed loop runs on it, and its option is checked."""

import dataclasses
import warnings

import numpy as np
import pytest

from lexmpc import LexMPC, SpecError, load_problem
from lexmpc.cli import main
from lexmpc.controllers.mpc.condensed_qp import CondensedLevelQP, Condensing
from lexmpc.controllers.mpc.level_qp import LevelQP
from lexmpc.experiments.bench import row_violations
from lexmpc.qp import QPSolver, resolve

#: a closed loop's configuration: the problem's overrides (the MPC's default mode, N = 25)
CONFIGS = {
    "paper": ["rate_weight=0"],
    "rates": ["rate_weight=0.01"],
    "rate-bounds": ["rate_weight=0.01", "rate_max=20"],
    "limits": ["rate_weight=0", "q_min=[-inf, pi/6-0.05, -inf]"],      # S x_k <= b_k active along the horizon
}
STEPS = 2
#: the references, on the sparse QP: CLARABEL at tight settings (no solver cache between solves), and
#: DAQP through CVXPY (an exact active set; its multipliers carry CVXPY's proximal term, 1e-5)
CLARABEL = QPSolver("CLARABEL", {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11}, warm_start=False)
EXACT = QPSolver("DAQP", {"primal_tol": 1e-12}, warm_start=False)
#: how near CLARABEL's inputs come: with joint limits active along the horizon, the level's cost is flat
#: (curvature 2 phi h = 4e-3) in directions an interior point stops short in, by 1e-5 at a gap of 1e-11
CLARABEL_U = {"limits": 1e-4}


def capture(overrides):
    """The level QPs (level, Linearization, rows, rates) a few steps of the closed loop set."""
    problem = load_problem("cart-arm", overrides)
    mpc = problem.controller("mpc")
    caught = []
    for level in mpc.levels:
        original = level.qp.set

        def spy(lin, rows, rates=None, _original=original, _level=level):
            caught.append((_level, lin, rows, rates))
            return _original(lin, rows, rates)

        level.qp.set = spy
    problem.simulate(mpc, duration=STEPS * problem.scenario.dt, progress=False)
    return mpc, caught


@pytest.fixture(scope="module", params=list(CONFIGS))
def qps(request):
    """The first and the last QP of every level's SQP at each step."""
    mpc, caught = capture(CONFIGS[request.param])
    chosen = [c for i, c in enumerate(caught) if i in (0, len(caught) - 1) or caught[i - 1][0] is not c[0]
              or caught[i + 1][0] is not c[0]]
    return request.param, mpc, chosen


def solve(qp, solver, lin, rows, rates):
    qp.set(lin, rows, rates)
    out = qp.solve(solver)
    assert out.ok, (out.status, out.reason)
    return qp.solution()


def objective(qp, lin, rows, X, U):
    """The sparse QP's cost at (X, U), the slacks at their least (its Parameters as last solved)."""
    qp.x.value, qp.u.value = X.reshape(-1), U.reshape(-1)
    if qp.delta is not None:
        qp.delta.value = np.maximum(rows.Gs @ U[0] - rows.hs, 0.0)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY", category=RuntimeWarning)
        return float(qp.cvxpy_problem.objective.value)


def test_condensed_solutions_equal_the_sparse_qp(qps):
    """DAQP and PROXQP on the dense path and CLARABEL on the condensed QP's CVXPY form give the sparse
    QP's solution: U and X to 1e-7 of its exact active-set solution (DAQP through CVXPY) and of
    CLARABEL's at tight settings (to 1e-4 where CLARABEL stops short, with the same cost to 1e-10),
    the terminal multipliers to 1e-5 (relative to max(1, |mu|)) of CLARABEL's."""
    name, mpc, chosen = qps
    assert mpc.levels[0].qp.rates is not None or name in ("paper", "limits")
    if name == "limits":
        assert all(lv.qp.bl is not None for lv in mpc.levels)
    exact = {lv.p: lv.make_qp(False) for lv in mpc.levels}
    sparse = {lv.p: lv.make_qp(False) for lv in mpc.levels}
    condensed = {lv.p: lv.make_qp(True) for lv in mpc.levels}
    checked = {lv.p: lv.make_qp(True) for lv in mpc.levels}
    assert all(isinstance(q, LevelQP) for q in sparse.values())
    assert all(isinstance(q, CondensedLevelQP) and q.is_dpp() for q in condensed.values())
    daqp, proxqp = QPSolver("DAQP", path="dense"), QPSolver("PROXQP", path="dense")
    tol_u = CLARABEL_U.get(name, 1e-7)
    active = 0
    for level, lin, rows, rates in chosen:
        Xe, Ue, _ = solve(exact[level.p], EXACT, lin, rows, rates)
        Xr, Ur, mur = solve(sparse[level.p], CLARABEL, lin, rows, rates)
        scale = max(1.0, float(np.max(mur)))
        active += int(np.max(mur) > 1e-6)
        assert np.max(np.abs(Ue - Ur)) <= tol_u
        for qp, solver in ((condensed[level.p], daqp), (condensed[level.p], proxqp), (checked[level.p], CLARABEL)):
            X, U, mu = solve(qp, solver, lin, rows, rates)
            assert X.shape == Xr.shape and U.shape == Ur.shape and mu.shape == mur.shape
            near = 1e-7 if solver.path == "dense" else tol_u
            assert np.max(np.abs(U - Ue)) <= near and np.max(np.abs(X - Xe)) <= near, (solver.name, level.p)
            assert np.max(np.abs(U - Ur)) <= tol_u and np.max(np.abs(X - Xr)) <= tol_u, (solver.name, level.p)
            assert np.all(mu >= 0.0) and np.max(np.abs(mu - mur)) <= 1e-5 * scale, (solver.name, level.p, mu, mur)
            if solver is daqp:
                f, fr = objective(sparse[level.p], lin, rows, X, U), objective(sparse[level.p], lin, rows, Xr, Ur)
                assert abs(f - fr) <= 1e-10 * (1 + abs(fr))
    assert active, "some terminal bound should be active"
    assert {lv.p for lv, *_ in chosen} == {1, 2}


def test_first_step_rows_and_every_row_hold_exactly(qps):
    """On DAQP's condensed solution: the hard first-step rows, the slacked rows (at the least slack),
    the input bounds, the terminal bounds, the joint limits along the horizon and the rate bounds
    hold to 1e-9 (relative to 1 + |rhs|)."""
    name, mpc, chosen = qps
    daqp = QPSolver("DAQP", path="dense")
    worst, limit_active = 0.0, 0
    for level, lin, rows, rates in chosen:
        qp = level.make_qp(True)
        X, U, _ = solve(qp, daqp, lin, rows, rates)
        u0 = U[0]
        checks = [(rows.Gh @ u0, rows.hh), (lin.Gt @ X[-1], lin.ht), (U, level.u_max), (-U, -level.u_min)]
        if level.limits is not None:
            checks.append(((X @ level.limits[0].T).reshape(-1), lin.bl))
            limit_active += int(np.min(lin.bl - checks[-1][0]) < 1e-9)
        if rates is not None and rates.rates.has_bounds:
            lo, hi = rates.first_box()
            step = rates.rates.max * rates.h
            checks += [(u0, hi), (-u0, -lo), (np.abs(np.diff(U, axis=0)), np.broadcast_to(step, U[1:].shape))]
        for lhs, rhs in checks:
            rhs = np.broadcast_to(rhs, np.shape(lhs))
            finite = np.isfinite(rhs)
            worst = max(worst, float(np.max((lhs[finite] - rhs[finite]) / (1 + np.abs(rhs[finite])), initial=0.0)))
    assert worst <= 1e-9
    assert limit_active or name != "limits"


def test_the_condensing(qps):
    """x_{k+1} = g_k + Gamma_k u reproduces the linearized model step by step, and the quadratic is the
    cost's (the dense path's data), at a random u."""
    _, mpc, chosen = qps
    rng = np.random.default_rng(1)
    level, lin, rows, rates = chosen[-1]
    N, nx, nu = lin.B.shape
    cond = Condensing(N, nx, nu)
    for _ in range(2):                                        # the work arrays kept between calls
        u = rng.standard_normal(N * nu)
        P = cond.prediction(lin.A, lin.B, lin.c)
        X, x, c = [], None, lin.c.reshape(N, nx)
        for k in range(N):
            x = lin.B[k] @ u[k * nu:(k + 1) * nu] + c[k] + (0.0 if k == 0 else lin.A[k] @ x)
            X.append(x)
        assert np.max(np.abs(P[:, :, 0] + P[:, :, 1:] @ u - np.array(X))) <= 1e-9 * (1 + np.max(np.abs(X)))
        wW = cond.quadratic(lin.A, lin.B, P, lin.E, lin.e, lin.R, lin.r)
        Xs = np.array(X)

        def cost(Xs):
            return np.sum((np.einsum("kij,kj->ki", lin.E, Xs).reshape(-1) - lin.e) ** 2) + np.sum(
                (lin.R @ Xs[-1] - lin.r) ** 2)

        X0 = P[:, :, 0]
        model = cost(X0) + u @ wW[:, 1:] @ u + 2 * wW[:, 0] @ u
        assert abs(model - cost(Xs)) <= 1e-9 * cost(Xs)
        lin.c = lin.c + 0.01                                  # other data for the second call
    lin.c = lin.c - 0.02


def test_a_prepared_condensing_embeds_the_measured_state_exactly(qps):
    """The real-time iteration's split: a QP condensed around a trajectory from a predicted x_ref
    (CondensedLevelQP.prepare) and given the measured x_0 afterwards (solve_prepared) is the QP of the
    same affine model condensed at once, x_1 = A_0 x_0 + (c_0 - A_0 x_ref) + B_0 u_0: inputs, states
    and terminal multipliers to 1e-9, with and without rate terms and joint limits."""
    name, mpc, chosen = qps
    rng = np.random.default_rng(3)
    solver = resolve("realtime")
    for level, lin, rows, rates in chosen[:3]:
        N, nx, nu = lin.B.shape
        x_ref = rng.standard_normal(nx) * 1e-2                 # a prediction off the measured state by 1e-2
        x0 = np.zeros(nx)                                      # the linearization's own x_0 is in c_0
        prepared = level.make_qp(condensed=True)
        prepared.prepare(lin, x_ref)
        assert prepared.prepared
        ht = lin.ht.copy()
        out = prepared.solve_prepared(solver, x0, ht, rows, rates)
        assert out.ok, (out.status, out.reason)
        assert not prepared.prepared                            # used once
        X_p, U_p, mu_p = prepared.solution()
        once = level.make_qp(condensed=True)
        moved = dataclasses.replace(lin, c=lin.c.copy())
        moved.c[:nx] += lin.A[0] @ (x0 - x_ref)
        X_o, U_o, mu_o = solve(once, solver, moved, rows, rates)
        scale = 1.0 + np.max(np.abs(U_o))
        assert np.max(np.abs(U_p - U_o)) <= 1e-9 * scale, name
        assert np.max(np.abs(X_p - X_o)) <= 1e-9 * (1.0 + np.max(np.abs(X_o))), name
        assert np.max(np.abs(mu_p - mu_o)) <= 1e-9 * (1.0 + np.max(mu_o)), name
    bad = chosen[0][0].make_qp(condensed=True)
    out = bad.solve_prepared(solver, np.zeros(chosen[0][1].B.shape[1]), chosen[0][1].ht, chosen[0][2], chosen[0][3])
    assert not out.ok and "nothing prepared" in out.reason


def test_a_failure_is_a_failed_outcome_not_an_exception():
    """NaN data, and an infeasible QP (a hard row u_0,1 <= -1000 against |u| <= 12), fail, counted by
    the solver; the next good QP solves."""
    _, caught = capture(["rate_weight=0", "u_max=12"])
    level, lin, rows, rates = caught[0]
    G = np.zeros_like(rows.Gh)
    G[:, 0] = 1.0
    infeasible = type(rows)(G, np.full(len(rows.hh), -1e3), rows.Gs, rows.hs)
    for path, name in (("dense", "DAQP"), ("dense", "PROXQP"), ("cvxpy", "CLARABEL")):
        solver = QPSolver(name, path=path)
        qp = level.make_qp(True)
        bad = type(lin)(**{**vars(lin), "B": np.full_like(lin.B, np.nan)})
        qp.set(bad, rows, rates)
        out = qp.solve(solver)
        assert not out.ok and out.status == "bad_data", (name, out)
        with pytest.raises(RuntimeError, match="did not succeed"):
            qp.solution()
        qp = level.make_qp(True)
        qp.set(lin, infeasible, rates)
        calls, failures = solver.calls, solver.failures
        out = qp.solve(solver)
        assert not out.ok and "infeasible" in out.status, (name, out)
        assert solver.calls == calls + 1 and solver.failures == failures + 1
        qp.set(lin, rows, rates)
        assert qp.solve(solver).ok


def test_a_solver_exception_is_a_failed_outcome(monkeypatch):
    import daqp
    _, caught = capture(["rate_weight=0"])
    level, lin, rows, rates = caught[0]

    def broken(*args, **kwargs):
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(daqp, "solve", broken)
    qp = level.make_qp(True)
    qp.set(lin, rows, rates)
    solver = QPSolver("DAQP", path="dense")
    out = qp.solve(solver)
    assert not out.ok and out.status == "solver_error" and "ZeroDivisionError" in out.reason
    assert solver.failures == 1
    out = qp.solve(QPSolver("OSQP", path="direct"))           # a sparse-only path: refused, not raised
    assert not out.ok and out.status == "bad_data" and "dense or the cvxpy path" in out.reason


def test_the_realtime_mode_runs_on_the_condensed_qp():
    """1 s of the realtime mode's Python SQP (its default QP: the condensed QP, DAQP on the dense path):
    no fallback, no failure, the first-step rows exact at every step, and the inputs of the sparse
    realtime loop (direct OSQP) over the first steps."""
    problem = load_problem("cart-arm", {"duration": 1.0})
    mpc = problem.controller("mpc", mode="realtime", compiled_sqp=False)
    assert mpc.condensed and mpc.solver.name == "DAQP" and mpc.solver.path == "dense"
    assert all(isinstance(lv.qp, CondensedLevelQP) for lv in mpc.levels)
    log = problem.simulate(mpc, progress=False)
    assert log.failures == 0 and log.fallbacks == 0 and mpc.solver.failures == 0 and mpc.solver.calls > 0
    v = row_violations(problem, log)
    assert v["clf_rows"] <= 1e-9 and v["priority_rows"] <= 1e-9
    sparse = problem.controller("mpc", mode="realtime", condensed=False)
    assert sparse.solver.path == "direct" and all(isinstance(lv.qp, LevelQP) for lv in sparse.levels)
    early = problem.simulate(sparse, duration=0.2, progress=False)
    assert np.max(np.abs(early.u - log.u[:len(early.u)])) <= 1e-5


def test_the_option_resolves_and_refuses_what_does_not_exist():
    q = resolve("realtime")
    assert (q.name, q.path) == ("DAQP", "dense")
    for kwargs in ({"solver": "OSQP"}, {"condensed": False}, {"direct": True}):
        q = resolve("realtime", **kwargs)
        assert (q.name, q.path) == ("OSQP", "direct"), kwargs
    assert resolve("realtime", solver="PROXQP").path == "dense"
    assert (resolve("realtime", condensed=True, direct=False).path, resolve("default", condensed=True).path) == (
        "cvxpy", "dense")
    assert resolve("default", condensed=True, solver="CLARABEL").path == "cvxpy"       # the condensed QP by name
    assert resolve("codegen").path == "codegen" and resolve("default").path == "dense"
    assert resolve("default", condensed=False).path == "cvxpy" and resolve("reference").path == "cvxpy"
    # above CONDENSED_MAX_INPUTS inputs the modes keep the sparse QP
    assert resolve("realtime", inputs=301).path == "direct" and resolve("default", inputs=301).path == "cvxpy"
    assert resolve("realtime", inputs=300).path == "dense"
    problem = load_problem("cart-arm")
    system, hierarchy = problem.system, problem.hierarchy
    for kwargs in ({"mode": "realtime", "condensed": True, "direct": True},
                   {"mode": "realtime", "solver": "OSQP", "condensed": True, "direct": True},
                   {"mode": "codegen", "condensed": True}, {"condensed": "yes"}, {"condensed": 1}):
        with pytest.raises(SpecError, match="condensed"):
            LexMPC(system, hierarchy, **kwargs)
    for name in ("OSQP", "CLARABEL"):
        with pytest.raises(SpecError, match="dense path exists for DAQP and PROXQP only"):
            QPSolver(name, path="dense")
    mpc = LexMPC(system, hierarchy, mode="default", condensed=True, direct=False)
    assert mpc.solver.path == "cvxpy" and all(isinstance(lv.qp, CondensedLevelQP) for lv in mpc.levels)
    assert not LexMPC(system, hierarchy, mode="realtime", intervals=101).condensed


def test_the_command_line_takes_the_option(tmp_path, capsys):
    args = ["run", "cart-arm", "--controller", "mpc", "--mode", "realtime", "--duration", "0.06", "--quiet"]
    assert main([*args, "--no-condensed", "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--condensed", "--out", str(tmp_path / "b")]) == 0
    assert main([*args, "--condensed", "--solver", "OSQP", "--out", str(tmp_path / "c")]) == 0    # OSQP on CVXPY
    assert main(["run", "cart-arm", "--controller", "pointwise", "--condensed", "--quiet",
                 "--out", str(tmp_path / "d")]) == 2
    assert "--condensed" in capsys.readouterr().err
