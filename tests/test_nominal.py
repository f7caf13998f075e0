"""The nominal laws (39), (51), (65) at single states: CLF decrease for every served task, PD
commands realized exactly, finite and bounded torques at and near the singularity, and the CLF rows
(57)-(58) of TaskSpace against an independent derivative of V along the dynamics."""
import warnings

import numpy as np
import pytest
from helpers import log_uniform_offsets, random_states, singular_states

from lexmpc import Status, TaskSpace, load_problem
from lexmpc.controllers.stack import DAMPING_THRESHOLD
from lexmpc.model.derivatives import directional


def random_refs(problem, rng, feedforward=True):
    """Random references (yd, dyd, ddyd) per task; dyd = ddyd = 0 unless ``feedforward``."""
    refs = {}
    for task in problem.hierarchy.tasks:
        m = task.dim
        yd = rng.uniform(-1, 1, m) + (1.0 if task.name == "ee" else 0.0)
        dyd, ddyd = (rng.uniform(-1, 1, m), rng.uniform(-2, 2, m)) if feedforward else (np.zeros(m), np.zeros(m))
        refs[task.name] = (yd, dyd, ddyd)
    return refs


def states(rng, k):
    q, dq = random_states(rng, k)
    return np.concatenate([q, dq], -1)


def test_taskspace_clf_rows_match_derivative_of_v(problem, rng):
    """LfV + LgV u = d/dt V(eta(x)) along xdot(x, u) (constant references), by complex step."""
    arm = problem.system
    for x in states(rng, 50):
        refs = random_refs(problem, rng, feedforward=False)
        ts = TaskSpace(arm, problem.hierarchy, 0.0, x, refs)
        u = rng.uniform(-20, 20, 3)
        for task in problem.hierarchy.tasks:
            out, yd = task.output, refs[task.name][0]

            def V_of_x(z, out=out, yd=yd, clf=task.clf):
                q, dq = z[..., :3], z[..., 3:]
                eta = np.concatenate([out.value(q) - yd, np.einsum("...ij,...j->...i", out.jacobian(q), dq)], -1)
                return clf.V(eta)
            Vdot = directional(V_of_x, x, arm.xdot(x, u))
            row = ts.rows[task.name]
            assert row.V == pytest.approx(V_of_x(x), rel=1e-14)
            assert row.LfV + row.LgV @ u == pytest.approx(Vdot, rel=1e-9, abs=1e-9)
            assert row.sigma == pytest.approx(task.clf.c3 * row.V, rel=1e-14)


def served_states(problem, law, rng, k):
    """(u, task space, stack) of ``law`` on k random states and references, keeping those away from
    the singularity (where levels 1 and 2 are served exactly)."""
    for x in states(rng, k):
        u, ts, stack = law.evaluate(0.0, x, random_refs(problem, rng))
        if stack.conditioning[1] >= 2 * DAMPING_THRESHOLD:
            yield u, ts, stack


def test_min_norm_clf_decrease_on_served_levels(problem, rng):
    """Levels 1 and 2 (away from the singularity): Vdot_i = LfV_i + LgV_i u <= -sigma_i, with
    equality when the CLF constraint is active (psi0 > 0). Level 3 is never served (N_3 = 0)."""
    law = problem.controller("nominal")
    checked, active = 0, 0
    for u, ts, stack in served_states(problem, law, rng, 400):
        checked += 1
        for name in ("cart", "ee"):
            r = ts.rows[name]
            Vdot = r.LfV + r.LgV @ u
            scale = abs(r.LfV) + np.abs(r.LgV) @ np.abs(u) + r.sigma + 1e-300
            assert Vdot + r.sigma <= 1e-9 * scale
            psi0, _ = problem.hierarchy[name].clf.psi(r.eta)
            if psi0 > 0:
                active += 1
                assert abs(Vdot + r.sigma) <= 1e-9 * scale
        np.testing.assert_allclose(stack.W_sr[2], 0.0, atol=1e-12)
    assert checked > 250 and active > 100


def test_pd_commands_are_realized_on_served_levels(problem, rng):
    """(65) with (39): ddy_i = -Kp e_i - Kd de_i + ddy_d,i for levels 1 and 2 away from the singularity."""
    law = problem.controller("pd")
    kp, kd = problem.params["kp"], problem.params["kd"]
    checked = 0
    for u, ts, _stack in served_states(problem, law, rng, 200):
        checked += 1
        for name in ("cart", "ee"):
            r = ts.rows[name]
            m = r.y.size
            want = -kp * r.eta[:m] - kd * r.eta[m:] + r.ddyd
            np.testing.assert_allclose(ts.task_acceleration(name, u), want, rtol=0,
                                       atol=1e-9 * max(1.0, np.abs(want).max()))
    assert checked > 100


@pytest.mark.parametrize("name", ["nominal", "pd"])
def test_finite_bounded_torque_at_and_near_singularity(problem, rng, name):
    law = problem.controller(name)
    refs = problem.references().at(0.0)
    offsets = np.concatenate([np.zeros(50), log_uniform_offsets(rng, 150)])
    q, dq = singular_states(rng, offsets.size, offsets)
    worst = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")            # no overflow / invalid-value warnings either
        for qk, dqk in zip(q, dq):
            u, _, stack = law.evaluate(0.0, np.concatenate([qk, dqk]), refs)
            assert np.all(np.isfinite(u))
            worst = max(worst, np.abs(u).max())
            assert stack.conditioning[1] < 2 * DAMPING_THRESHOLD   # these states really are near-singular
    assert worst < 1e4


def test_no_nan_when_n3_vanishes(problem, rng):
    """Default case (generic states): N_3 = 0, W_3 = 0, level 3 gets tau = 0 and u stays finite."""
    law = problem.controller("nominal")
    for x in states(rng, 100):
        if abs(np.sin(x[1] - x[2])) < 0.1:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            u, ts, stack = law.evaluate(0.0, x, random_refs(problem, rng))
        assert np.abs(stack.N[2]).max() < 1e-9
        assert stack.conditioning[2] < 1e-12
        np.testing.assert_array_equal(stack.W_sr[2], 0.0)          # exactly no action on level 3
        assert np.all(np.isfinite(u))
        res = law.step(0.0, x, problem.references())
        assert res.fallback is None and res.status == (Status.OK,) and np.all(np.isfinite(res.u))


def test_input_bounds_clip(rng):
    pb = load_problem("cart-arm", {"u_max": 2.0})
    law = pb.controller("pd")
    refs = pb.references().at(0.0)
    us = np.array([law.kappa(0.0, x, refs) for x in states(rng, 50)])
    assert np.abs(us).max() <= 2.0 and np.isclose(np.abs(us).max(), 2.0)
