"""The teaching systems: the planar chain's closed-form model (against the cart-arm for n = 2, and its
mechanics for other n), their outputs' derivatives, and what each example is meant to teach."""
import numpy as np
import pytest

from lexmpc import load_problem
from lexmpc.model import directional, jacobian, rk4_zoh
from lexmpc.problems.cart_arm import CartArm
from lexmpc.problems.planar_chain import PlanarChain


def states(rng, n, k=20):
    return rng.uniform(-3, 3, (k, n)), rng.uniform(-2, 2, (k, n))


def test_a_two_link_chain_on_a_cart_is_the_cart_arm(rng):
    arm, chain = CartArm(), PlanarChain(2, m=1.0, L=1.0, cart=True, m0=2.0)
    q, dq = states(rng, 3)
    for f in ("mass_matrix", "gravity"):
        np.testing.assert_allclose(getattr(chain, f)(q), getattr(arm, f)(q), atol=1e-13)
    np.testing.assert_allclose(chain.bias(q, dq), arm.bias(q, dq), atol=1e-12)
    np.testing.assert_allclose(chain.energy(q, dq), arm.energy(q, dq), atol=1e-12)
    np.testing.assert_allclose(chain.point(2).jacobian(q), arm.end_effector().jacobian(q), atol=1e-13)


@pytest.mark.parametrize("n, cart", [(1, False), (3, False), (4, True)])
def test_chain_mechanics(rng, n, cart):
    """M symmetric positive definite, bias = C dq + G, Mdot - 2C skew-symmetric, G = dP/dq."""
    chain = PlanarChain(n, m=[1.0 + 0.3 * k for k in range(n)], L=[1.0 - 0.1 * k for k in range(n)], cart=cart)
    q, dq = states(rng, chain.n)
    M = chain.mass_matrix(q)
    assert np.allclose(M, np.swapaxes(M, -1, -2)) and np.linalg.eigvalsh(M).min() > 0
    C = chain.coriolis_matrix(q, dq)
    np.testing.assert_allclose(chain.bias(q, dq), np.einsum("...ij,...j->...i", C, dq) + chain.gravity(q), atol=1e-12)
    Mdot = directional(chain.mass_matrix, q, dq)
    S = Mdot - 2 * C
    assert np.max(np.abs(S + np.swapaxes(S, -1, -2))) < 1e-12
    potential = lambda qq: chain.energy(qq, np.zeros_like(qq))[..., None]
    np.testing.assert_allclose(jacobian(potential, q)[..., 0, :], chain.gravity(q), atol=1e-12)


def test_chain_energy_is_conserved_in_free_motion():
    chain = PlanarChain(3, cart=True)
    x = np.array([0.0, 0.3, 0.6, 0.9, 0.5, -1.0, 0.8, 0.2])
    E0 = chain.energy(x[:4], x[4:])
    for _ in range(400):                              # 2 s at 5 ms (20 substeps of 0.25 ms)
        x = rk4_zoh(chain, x, np.zeros(4), 5e-3, 20)
    assert abs(chain.energy(x[:4], x[4:]) - E0) < 1e-6


@pytest.mark.parametrize("output", ["point", "posture", "com"])
def test_chain_outputs_against_finite_differences(rng, output):
    chain = PlanarChain(3, cart=True)
    out = {"point": chain.point(2), "posture": chain.posture(), "com": chain.centre_of_mass()}[output]
    q, dq = states(rng, chain.n, 10)
    J = out.jacobian(q)
    J_fd = jacobian(out.value, q, complex_step=False)
    assert np.max(np.abs(J - J_fd)) < 1e-7 * max(1.0, np.max(np.abs(J)))
    s = 1e-4
    for k in range(len(q)):                           # Jdot dq = d^2/ds^2 h(q + s dq)
        second = (out.value(q[k] + s * dq[k]) - 2 * out.value(q[k]) + out.value(q[k] - s * dq[k])) / s**2
        assert np.max(np.abs(out.jdot_dq(q[k], dq[k]) - second)) < 1e-5 * max(1.0, np.max(np.abs(second)))


def test_point_mass_teaches_strict_priority():
    """Level 1 (x) converges; level 2 wants x elsewhere too: it gets y, never x."""
    problem = load_problem("point-mass")
    log = problem.simulate(problem.controller("nominal"), progress=False)
    x_goal, goal = problem.params["x_goal"], np.array(problem.params["position_goal"])
    assert abs(log.y["x"][-1, 0] - x_goal) < 0.2 * abs(x_goal)
    assert abs(log.y["position"][-1, 1] - goal[1]) < 0.2 * abs(goal[1])
    assert abs(log.y["position"][-1, 0] - goal[0]) > 1.5                # level 2's x is left to level 1


@pytest.mark.parametrize("name", ["planar-arm", "cart-chain"])
def test_the_chain_examples_run_with_the_nominal_law(name):
    problem = load_problem(name, {"duration": 1.0})
    log = problem.simulate(problem.controller("nominal"), progress=False)
    assert log.failures == 0 and not log.diverged
    e0 = np.linalg.norm(log.y["ee"][0] - log.yd["ee"][0])
    assert np.linalg.norm(log.y["ee"][-1] - log.yd["ee"][-1]) < e0            # the end effector moves towards its goal
