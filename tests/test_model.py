"""The cart-arm model (19): M SPD and consistent with the kinematics, C from Christoffel symbols
(Mdot - 2C skew), bias = C dq + G, G = grad of the potential energy, power balance dE/dt = dq.u."""
import numpy as np
import pytest
from helpers import make_paper_arm, paper_coriolis, random_states

from lexmpc import SpecError, System
from lexmpc.model import discretization
from lexmpc.model.derivatives import directional, jacobian
from lexmpc.problems.cart_arm import CartArm

K = 200


def mdot(arm, q, dq):
    """Mdot = sum_k dM/dq_k dq_k, by complex step along dq (batched)."""
    return directional(arm.mass_matrix, q, dq)


def test_mass_matrix_symmetric_positive_definite(arm, rng):
    q, _ = random_states(rng, K)
    M = arm.mass_matrix(q)
    assert M.shape == (K, 3, 3)
    np.testing.assert_array_equal(M, np.swapaxes(M, -1, -2))
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 1e-3 * eig.max()   # uniformly PD (the arm's inertia is bounded below)


def test_mass_matrix_matches_kinematics(rng):
    """M = sum_i m_i Jc_i^T Jc_i + I_i Jw_i^T Jw_i from the link centres of mass (independent of (54))."""
    arm = CartArm(m0=2.5, m1=1.3, m2=0.7, L1=1.1, L2=0.9, l1=0.4, l2=0.35, I1=0.11, I2=0.05, hc=0.2)
    q, _ = random_states(rng, 50)

    def centres(q):
        p, t1, t2 = q[..., 0], q[..., 1], q[..., 2]
        c0 = np.stack([p, arm.hc + 0 * p], -1)
        c1 = np.stack([p + arm.l1 * np.sin(t1), arm.hc + arm.l1 * np.cos(t1)], -1)
        c2 = np.stack([p + arm.L1 * np.sin(t1) + arm.l2 * np.sin(t2),
                       arm.hc + arm.L1 * np.cos(t1) + arm.l2 * np.cos(t2)], -1)
        return c0, c1, c2

    for qk in q:
        Jc = [jacobian(lambda z, i=i: centres(z)[i], qk) for i in range(3)]
        e1, e2 = np.eye(3)[1], np.eye(3)[2]
        M = (arm.m0 * Jc[0].T @ Jc[0] + arm.m1 * Jc[1].T @ Jc[1] + arm.m2 * Jc[2].T @ Jc[2]
             + arm.I1 * np.outer(e1, e1) + arm.I2 * np.outer(e2, e2))
        np.testing.assert_allclose(arm.mass_matrix(qk), M, rtol=0, atol=1e-13)


def test_mdot_minus_2c_is_skew_symmetric(arm, rng):
    q, dq = random_states(rng, K)
    S = mdot(arm, q, dq) - 2.0 * arm.coriolis_matrix(q, dq)
    scale = np.abs(mdot(arm, q, dq)).max()
    assert scale > 1.0           # the check is not vacuous
    assert np.abs(S + np.swapaxes(S, -1, -2)).max() <= 1e-12 * scale


def test_paper_coriolis_is_not_skew_symmetric(arm, rng):
    """The same check rejects the paper's C (dtheta1 in entry (2,3)): the test discriminates."""
    q, dq = random_states(rng, K)
    S = mdot(arm, q, dq) - 2.0 * paper_coriolis(arm, q, dq)
    asym = np.abs(S + np.swapaxes(S, -1, -2)).max(axis=(-2, -1))
    # (S + S^T)[1,2] = 2 c sin(th1 - th2) (dth2 - dth1): large on generic states
    expected = 2 * arm.c * np.abs(np.sin(q[:, 1] - q[:, 2]) * (dq[:, 2] - dq[:, 1]))
    np.testing.assert_allclose(asym, expected, rtol=1e-10, atol=1e-12)
    assert asym.max() > 1.0


def test_bias_is_coriolis_times_dq_plus_gravity(arm, rng):
    q, dq = random_states(rng, K)
    expected = np.einsum("...ij,...j->...i", arm.coriolis_matrix(q, dq), dq) + arm.gravity(q)
    np.testing.assert_allclose(arm.bias(q, dq), expected, rtol=0, atol=1e-12)


def test_gravity_is_gradient_of_potential_energy(arm, rng):
    q, _ = random_states(rng, K)
    potential = lambda z: arm.energy(z, np.zeros(z.shape))[..., None]    # noqa: E731
    grad = jacobian(potential, q)[..., 0, :]
    np.testing.assert_allclose(arm.gravity(q), grad, rtol=0, atol=1e-12)


def test_power_balance(arm, rng):
    """dE/dt along xdot(x, u) equals dq . u: zero for u = 0 (free motion conserves energy)."""
    q, dq = random_states(rng, K)
    u = rng.uniform(-10, 10, (K, 3))
    x = np.concatenate([q, dq], -1)
    E = lambda z: arm.energy(z[..., :3], z[..., 3:])     # noqa: E731
    for uu, power in ((np.zeros_like(u), np.zeros(K)), (u, np.sum(dq * u, -1))):
        dE = directional(E, x, arm.xdot(x, uu))
        np.testing.assert_allclose(dE, power, rtol=0, atol=1e-10)


def test_power_balance_fails_with_paper_coriolis(rng):
    paper = make_paper_arm()
    q, dq = random_states(rng, K)
    x = np.concatenate([q, dq], -1)
    E = lambda z: paper.energy(z[..., :3], z[..., 3:])   # noqa: E731
    dE = directional(E, x, paper.xdot(x, np.zeros((K, 3))))
    assert np.abs(dE).max() > 1.0


def test_batched_equals_pointwise(arm, rng):
    q, dq = random_states(rng, 5)
    u = rng.normal(size=(5, 3))
    M, b, xd = arm.mass_matrix(q), arm.bias(q, dq), arm.xdot(np.concatenate([q, dq], -1), u)
    for k in range(5):
        np.testing.assert_allclose(M[k], arm.mass_matrix(q[k]), rtol=0, atol=0)
        np.testing.assert_allclose(b[k], arm.bias(q[k], dq[k]), rtol=0, atol=0)
        np.testing.assert_allclose(xd[k], arm.xdot(np.concatenate([q[k], dq[k]]), u[k]), rtol=1e-14, atol=1e-14)


def test_forward_dynamics_inverts_the_equation_of_motion(arm, rng):
    q, dq = random_states(rng, K)
    u = rng.uniform(-10, 10, (K, 3))
    ddq = arm.forward_dynamics(q, dq, u)
    lhs = np.einsum("...ij,...j->...i", arm.mass_matrix(q), ddq) + arm.bias(q, dq)
    np.testing.assert_allclose(lhs, u, rtol=0, atol=1e-11)
    # the control-affine form (52)-(53) agrees with xdot
    x = np.concatenate([q[0], dq[0]])
    f, g = arm.f_g(x)
    np.testing.assert_allclose(f + g @ u[0], arm.xdot(x, u[0]), rtol=0, atol=1e-12)


@pytest.mark.parametrize("kw", [dict(m0=0), dict(L1=-1), dict(u_max=[1, 0, 1])])
def test_bad_physical_parameters_raise(kw):
    with pytest.raises(SpecError) as info:
        CartArm(**kw)
    assert info.value.field == next(iter(kw))


def test_closed_form_forward_dynamics_equals_the_generic_solve(arm, rng):
    """The cart-arm's one-state fast path (cofactors, math module) against M^-1 (u - C dq - G)."""
    for _ in range(200):
        q, dq, u = rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3), rng.uniform(-20, 20, 3)
        fast = arm.forward_dynamics(q, dq, u)
        slow = System.forward_dynamics(arm, q, dq, u)
        assert np.max(np.abs(fast - slow)) <= 1e-12 * max(1.0, np.max(np.abs(slow)))
    q, dq, u = rng.uniform(-3, 3, (4, 7, 3)), rng.uniform(-3, 3, (4, 7, 3)), rng.uniform(-20, 20, (4, 7, 3))
    fast, slow = arm.forward_dynamics(q, dq, u), System.forward_dynamics(arm, q, dq, u)   # batched
    assert fast.shape == (4, 7, 3) and np.max(np.abs(fast - slow)) <= 1e-12 * np.max(np.abs(slow))
    qc = q + 1e-30j * rng.uniform(-1, 1, q.shape)                                          # complex step
    fast, slow = arm.forward_dynamics(qc, dq, u), System.forward_dynamics(arm, qc, dq, u)
    assert np.max(np.abs(fast.real - slow.real)) <= 1e-12 * np.max(np.abs(slow.real))
    assert np.max(np.abs(fast.imag - slow.imag)) <= 1e-12 * np.max(np.abs(slow.imag))


def test_float_rk4_equals_the_numpy_rk4(arm, rng):
    """rk4_zoh's plain-float path (one real state) against the same RK4 through numpy."""
    for _ in range(50):
        x, u = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)]), rng.uniform(-20, 20, 3)
        fast = discretization.rk4_zoh(arm, x, u, 0.02, 3)
        slow = discretization.rk4_zoh(arm, x[None, :], u[None, :], 0.02, 3)[0]      # batched: numpy path
        assert np.max(np.abs(fast - slow)) <= 1e-12 * max(1.0, np.max(np.abs(slow)))
