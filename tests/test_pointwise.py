"""The pointwise hierarchical CLF-QP (14)-(15): closed-form agreement, strict priority, bounds."""
import numpy as np
import pytest

from lexmpc import FallbackKind, Hierarchy, PointwiseCLFQP, References, Task, TaskSpace, load_problem
from lexmpc.controllers.rows import first_step_rows
from lexmpc.problems.cart_arm import CartArm


def random_states(rng, k):
    q = np.column_stack([rng.uniform(-1, 1, k), rng.uniform(-np.pi, np.pi, (k, 2))])
    return np.hstack([q, rng.uniform(-2, 2, (k, 3))])


@pytest.mark.parametrize("task", ["cart", "ee"])
def test_one_level_equals_the_closed_form_min_norm_law(task):
    """min |u|^2 s.t. LfV + LgV u + sigma <= 0 has the solution (6): -psi0 psi1 / |psi1|^2 if psi0 > 0."""
    arm = CartArm()
    out = arm.cart_position() if task == "cart" else arm.end_effector()
    h = Hierarchy([[Task(task, out, clf_epsilon=3.0)]])
    qp = PointwiseCLFQP(arm, h, solver="CLARABEL")
    refs = References(h, {task: np.full(out.dim, 0.3)})
    rng = np.random.default_rng(7)
    active = 0
    for x in random_states(rng, 40):
        r = qp.step(0.0, x, refs)
        row = TaskSpace(arm, h, 0.0, x, refs.at(0.0)).rows[task]
        psi0, psi1 = row.LfV + row.sigma, row.LgV
        closed = -psi0 * psi1 / (psi1 @ psi1) if psi0 > 0 else np.zeros(3)
        active += psi0 > 0
        assert r.fallback is None
        assert np.max(np.abs(r.u - closed)) < 1e-6 * max(1.0, np.max(np.abs(closed)))
    assert 5 < active < 40           # both branches of (6) were exercised


def test_priority_rows_hold_and_level_one_clf_rows_hold():
    problem = load_problem("cart-arm")
    ctrl = PointwiseCLFQP(problem.system, problem.hierarchy, solver="CLARABEL")
    refs = problem.references()
    rng = np.random.default_rng(1)
    for x in random_states(rng, 30):
        r = ctrl.step(0.0, x, refs)
        if r.fallback is not None:
            continue
        ts = TaskSpace(problem.system, problem.hierarchy, 0.0, x, refs.at(0.0))
        r1 = first_step_rows(ts, problem.hierarchy, 1, None)
        assert np.all(r1.Gh @ r.u <= r1.hh + 1e-7 * (1 + np.abs(r1.hh)))


def test_an_infeasible_level_is_reported_and_handled():
    """Bounds far below gravity make level 1 infeasible: the nominal (clipped) input is used and counted."""
    problem = load_problem("cart-arm", {"u_max": 0.01, "duration": 0.2})
    ctrl = problem.controller("pointwise")
    log = problem.simulate(ctrl, progress=False)
    assert log.fallbacks == len(log.t) and log.failures == len(log.t)
    assert np.all(np.abs(log.u) <= 0.01 + 1e-12)
    assert all(f.kind is FallbackKind.NOMINAL_INPUT for f in log.fallback)


def test_every_level_is_dpp():
    problem = load_problem("cart-arm")
    ctrl = PointwiseCLFQP(problem.system, problem.hierarchy)
    assert all(level.cvxpy_problem.is_dpp() for level in ctrl.levels)


@pytest.mark.parametrize("overrides", [["rate_weight=0", "pointwise_reference=zero"],
                                       ["rate_weight=0.01", "pointwise_reference=gravity", "rate_max=[40, 40, 40]"],
                                       ["pointwise_reference=nominal", "q_min=[-inf, pi/6-0.05, -inf]"]])
def test_the_dense_path_solves_the_same_qp_as_cvxpy(overrides):
    """DAQP on the dense form (the default) and CLARABEL at 1e-12 on the CVXPY form give the same
    input at random states, with the rate terms and bounds, u_ref and joint limits (the rate memory
    starts from a random previous input); the CLF and priority rows hold exactly on the dense path.
    The tolerance is CLARABEL's: an interior point ends up to 3e-6 from the optimum where the slack
    weights of 1e3 meet nearly active rows; the states where it fails are skipped. (OSQP, the
    checked path's default, fails on more of these QPs.)"""
    problem = load_problem("cart-arm", overrides)
    refs = problem.references()
    dense = problem.controller("pointwise")
    checked = problem.controller("pointwise", solver="CLARABEL",
                                 settings={"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12})
    assert dense.solver.path == "dense" and checked.solver.path == "cvxpy"
    rng = np.random.default_rng(3)
    compared = 0
    for x in random_states(rng, 40):
        x[1] = np.clip(x[1], np.pi / 6, np.pi)           # within the joint limit of the third case
        u_prev = rng.uniform(-3, 3, 3)
        for ctrl in (dense, checked):
            ctrl.reset()
            ctrl.set_previous_input(0.0, u_prev)
        a, b = dense.step(0.02, x, refs), checked.step(0.02, x, refs)
        assert a.fallback is None
        if b.fallback is not None:          # CLARABEL at 1e-12 stops short on some of these QPs
            continue
        compared += 1
        assert np.max(np.abs(a.u - b.u)) <= 1e-5 * (1.0 + np.max(np.abs(b.u)))
        ts = TaskSpace(problem.system, problem.hierarchy, 0.02, x, refs.at(0.02))
        for p, report in enumerate(a.levels, start=1):
            # relative to the rows' scale, as elsewhere: where level 1 sits in a corner of the rate box,
            # the clip of DAQP's input into the box (out by up to 1e-9) moves level 2's priority row
            # by |G_h| times that (7.8e-9 on a row of norm 9.8, with one BLAS kernel)
            rows = first_step_rows(ts, problem.hierarchy, p, None if p == 1 else a.levels[p - 2].u0,
                                   problem.barriers)
            assert report.hard_residual <= 1e-9 * (1.0 + np.abs(rows.hh).max())
    assert compared >= 30


def test_the_dense_path_gives_the_recorded_closed_loop_of_osqp():
    """Over 4 s of the case study DAQP (dense) and OSQP (CVXPY, polished) give the same inputs."""
    problem = load_problem("cart-arm", ["rate_weight=0", "pointwise_reference=zero", "duration=4"])
    logs = [problem.simulate(problem.controller("pointwise", **options), progress=False)
            for options in ({}, {"solver": "OSQP"})]
    assert logs[0].fallbacks == logs[1].fallbacks == 0
    assert np.max(np.abs(logs[0].u - logs[1].u)) <= 1e-9
