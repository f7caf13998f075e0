"""The dynamically consistent null-space stack (31)-(38): J_i M^-1 N_j = 0 for i < j (34), strict
priority of the level-by-level solve, and agreement with the closed-form A^-1 of (39) when A is
invertible."""
import numpy as np
import pytest
from helpers import level_data, log_uniform_offsets, random_states, singular_states, task_accelerations

from lexmpc import Hierarchy, NullSpaceStack
from lexmpc.controllers.stack import DAMPING_THRESHOLD, damped_gains

TOL = 1e-9


def projector_leak(Minv, Js, stack):
    """max over i < j of |J_i M^-1 N_j| / |J_i M^-1| (N_{k+1} = N_last included)."""
    Ns = stack.N + [stack.N_last]
    worst = 0.0
    for i, J in enumerate(Js):
        JM = J @ Minv
        for N in Ns[i + 1:]:
            worst = max(worst, np.abs(JM @ N).max() / np.abs(JM).max())
    return worst


def priority_deviation(arm, hierarchy, q, dq, rng):
    """Largest change of a higher level's task acceleration when every lower level's command changes.

    Relative to the size of the commands (max(1, |a|_inf)); commands are O(1) and re-drawn O(10).
    Also returns the largest change of u (to show the lower commands do act).
    """
    Minv, bias, Js, jdqs, bs = level_data(arm, hierarchy, q, dq)
    stack = NullSpaceStack(Minv, Js)
    accel = [rng.normal(size=J.shape[0]) for J in Js]
    u, _ = stack.solve(accel, bs)
    ddy = task_accelerations(Minv, bias, Js, jdqs, u)
    dev, du = 0.0, 0.0
    for p in range(1, len(Js)):
        changed = [a if l < p else 10 * rng.normal(size=a.shape) for l, a in enumerate(accel)]
        u2, _ = stack.solve(changed, bs)
        ddy2 = task_accelerations(Minv, bias, Js, jdqs, u2)
        scale = max(1.0, max(np.abs(a).max() for a in changed))
        dev = max(dev, max(np.abs(ddy2[i] - ddy[i]).max() for i in range(p)) / scale)
        du = max(du, np.abs(u2 - u).max())
    return dev, du


# ----- (34): J_i M^-1 N_j = 0 for i < j ----------------------------------------------------------

def _leaks(problem, q, dq):
    out = []
    for qk, dqk in zip(q, dq):
        Minv, _, Js, _, _ = level_data(problem.system, problem.hierarchy, qk, dqk)
        out.append(projector_leak(Minv, Js, NullSpaceStack(Minv, Js)))
    return np.array(out)


def test_null_space_property_generic_states(problem, rng):
    q, dq = random_states(rng, 300)
    assert _leaks(problem, q, dq).max() < TOL


def test_null_space_property_at_singularity(problem, rng):
    q, dq = singular_states(rng, 100)
    assert _leaks(problem, q, dq).max() < TOL


def test_null_space_property_near_singularity(problem, rng):
    """theta2 = theta1 + delta, |delta| in [1e-8, 1e-2]: (34) must still hold."""
    q, dq = singular_states(rng, 100, log_uniform_offsets(rng, 100))
    leaks = _leaks(problem, q, dq)
    assert leaks.max() < TOL, f"max |J_i M^-1 N_j| / |J_i M^-1| = {leaks.max():.2e}"


# ----- strict priority of the solve -----------------------------------------------------------------

def _priority(problem, q, dq, rng):
    res = np.array([priority_deviation(problem.system, problem.hierarchy, qk, dqk, rng) for qk, dqk in zip(q, dq)])
    return res[:, 0], res[:, 1]


def test_strict_priority_generic_states(problem, rng):
    """600 random states: lower-level commands do not move higher-level task accelerations."""
    q, dq = random_states(rng, 600)
    dev, du = _priority(problem, q, dq, rng)
    print(f"generic: max deviation {dev.max():.2e}")
    assert dev.max() < TOL
    assert np.median(du) > 1e-2          # the lower levels do change u: the test is not vacuous


def test_strict_priority_at_singularity(problem, rng):
    """200 states exactly at theta1 = theta2 (level 2 loses rank, N_3 != 0 so level 3 acts)."""
    q, dq = singular_states(rng, 200)
    dev, du = _priority(problem, q, dq, rng)
    print(f"at singularity: max deviation {dev.max():.2e}")
    assert dev.max() < TOL
    assert np.median(du) > 1e-2


def test_strict_priority_near_singularity(problem, rng):
    """200 states with theta2 = theta1 + delta, |delta| log-uniform in [1e-8, 1e-2]."""
    q, dq = singular_states(rng, 200, log_uniform_offsets(rng, 200))
    dev, _ = _priority(problem, q, dq, rng)
    print(f"near singularity: max deviation {dev.max():.2e}")
    assert dev.max() < TOL, f"max deviation {dev.max():.2e}"


# ----- the first level is always served; the case study's A is singular ---------------------------

def test_level_one_is_served_exactly(problem, rng):
    q, dq = random_states(rng, 100)
    qs, dqs = singular_states(rng, 50)
    for qk, dqk in zip(np.vstack([q, qs]), np.vstack([dq, dqs])):
        Minv, bias, Js, jdqs, bs = level_data(problem.system, problem.hierarchy, qk, dqk)
        accel = [rng.normal(size=J.shape[0]) for J in Js]
        u, _ = NullSpaceStack(Minv, Js).solve(accel, bs)
        ddy = task_accelerations(Minv, bias, Js, jdqs, u)
        np.testing.assert_allclose(ddy[0], accel[0], rtol=0, atol=1e-10)


def test_case_study_a_is_singular_and_n3_vanishes(problem, rng):
    """Tasks of 1 + 2 + 1 = 4 dimensions on 3 DOF: N_3 = 0, A (38) has rank 3, level 3 gets tau = 0."""
    q, dq = random_states(rng, 100)
    for qk, dqk in zip(q, dq):
        if abs(np.sin(qk[1] - qk[2])) < 0.1:
            continue
        Minv, _, Js, _, bs = level_data(problem.system, problem.hierarchy, qk, dqk)
        stack = NullSpaceStack(Minv, Js)
        assert np.abs(stack.N[2]).max() < 1e-9 * np.abs(stack.N[0]).max()
        A = np.vstack([J @ Minv @ stack.T() for J in Js])
        assert A.shape == (4, 4)
        s = np.linalg.svd(A, compute_uv=False)
        assert s[-1] < 1e-9 * s[0] and s[-2] > 1e-3 * s[0]
        u, taus = stack.solve([rng.normal(size=J.shape[0]) for J in Js], bs)
        assert np.all(np.isfinite(u))
        np.testing.assert_array_equal(taus[2], 0.0)


# ----- all levels feasible: the stack is the closed-form solution (39) ----------------------------

@pytest.fixture(scope="module")
def cart_ee(problem):
    h = problem.hierarchy
    return Hierarchy([[h["cart"]], [h["ee"]]])


def test_all_levels_feasible_reproduces_commands_and_a_inverse(problem, cart_ee, rng):
    arm = problem.system
    q, dq = random_states(rng, 300)
    checked = 0
    for qk, dqk in zip(q, dq):
        Minv, bias, Js, jdqs, bs = level_data(arm, cart_ee, qk, dqk)
        stack = NullSpaceStack(Minv, Js)
        if min(stack.conditioning) < 2 * DAMPING_THRESHOLD:
            continue                              # away from the singularity: no damping
        checked += 1
        accel = [rng.normal(size=J.shape[0]) * 3 for J in Js]
        u, taus = stack.solve(accel, bs)
        ddy = task_accelerations(Minv, bias, Js, jdqs, u)
        np.testing.assert_allclose(np.concatenate(ddy), np.concatenate(accel), rtol=0, atol=1e-9)
        # closed form (35)-(39): A = [J_i M^-1 T], tau = A^-1 (a - b), u = T tau
        T = stack.T()
        A = np.vstack([J @ Minv @ T for J in Js])
        np.testing.assert_allclose(A[:1, 1:], 0.0, atol=1e-12)            # block lower-triangular (38)
        tau = np.linalg.solve(A, np.concatenate(accel) - np.concatenate(bs))
        np.testing.assert_allclose(np.concatenate(taus), tau, rtol=1e-9, atol=1e-9 * np.abs(tau).max())
        np.testing.assert_allclose(u, T @ tau, rtol=1e-9, atol=1e-9 * np.abs(u).max())
    assert checked > 200


# ----- the singularity-robust inverse -------------------------------------------------------------

def test_damped_inverse_is_exact_away_from_singular_values():
    eig = np.array([0.05, 0.5, 3.0])
    np.testing.assert_allclose(damped_gains(eig, 3.0), 1.0 / eig, rtol=1e-14)   # all above 1e-2 * 3


def test_damped_inverse_damps_and_stays_bounded():
    s_ref, s_t = 1.0, DAMPING_THRESHOLD
    s = np.array([0.0, 1e-12, 1e-6, 1e-3, 0.5 * s_t, s_t * (1 - 1e-9), s_t, 2 * s_t])
    g = damped_gains(s, s_ref)
    assert np.all(g >= 0.0) and np.all(g <= 1.0 / s_t * (1 + 1e-9))        # bounded by about 1/s_t
    assert g[0] == 0.0                                                      # s = 0: no gain
    assert g[-3] == pytest.approx(g[-2], rel=1e-6)                          # continuous at s_t
    assert g[-1] == pytest.approx(1.0 / (2 * s_t), rel=1e-14)               # undamped above s_t
