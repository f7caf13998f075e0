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
