"""Task outputs (54)-(56): closed-form J and Jdot dq against complex-step / finite differences,
and the generic Output fallbacks (no jacobian / jdot given) against the closed forms."""
import numpy as np
import pytest
from helpers import random_states, singular_states

from lexmpc import Output, SpecError
from lexmpc.model.derivatives import directional, jacobian

K = 200
OUTPUTS = {"cart": lambda a: a.cart_position(), "ee": lambda a: a.end_effector(),
           "theta1": lambda a: a.joint(1)}


def rel(a, b):
    """Relative error |a - b| / |b|, per state (b == 0 exactly: the absolute error)."""
    num = np.linalg.norm(np.reshape(a - b, (len(a), -1)), axis=1)
    den = np.linalg.norm(np.reshape(b, (len(b), -1)), axis=1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), num)


def jdot_dq_reference(out, q, dq):
    """Jdot dq = d/ds [J(q + s dq) dq] at s = 0, by complex step on the closed-form J."""
    return directional(lambda z: np.einsum("...ij,...j->...i", out.jacobian(z), dq), q, dq)


@pytest.mark.parametrize("name", OUTPUTS)
def test_jacobian_matches_complex_step_and_finite_differences(arm, rng, name):
    out = OUTPUTS[name](arm)
    q, _ = random_states(rng, K)
    J = out.jacobian(q)
    assert J.shape == (K, out.dim, 3)
    assert rel(J, jacobian(out.value, q, complex_step=True)).max() < 1e-7
    assert rel(J, jacobian(out.value, q, complex_step=False)).max() < 1e-7


@pytest.mark.parametrize("name", OUTPUTS)
def test_jdot_dq_matches_derivative_of_j_dq(arm, rng, name):
    out = OUTPUTS[name](arm)
    q, dq = random_states(rng, K)
    jd = out.jdot_dq(q, dq)
    assert jd.shape == (K, out.dim)
    assert rel(jd, jdot_dq_reference(out, q, dq)).max() < 1e-7
    # and independently: the second derivative d^2/ds^2 h(q + s dq), central differences of
    # exact first directional derivatives, pointwise
    s = 1e-6
    for k in range(0, K, 20):
        d2 = (directional(out.value, q[k] + s * dq[k], dq[k])
              - directional(out.value, q[k] - s * dq[k], dq[k])) / (2 * s)
        np.testing.assert_allclose(jd[k], d2, rtol=1e-7, atol=1e-8 * np.sum(dq[k] ** 2))


def test_end_effector_values(arm):
    """Hand-computed end-effector position at q0 = (0, pi/6, pi/3) with L1 = L2 = 1, hc = 0."""
    y = arm.end_effector().value(np.array([0.0, np.pi / 6, np.pi / 3]))
    np.testing.assert_allclose(y, [0.5 + np.sqrt(3) / 2, np.sqrt(3) / 2 + 0.5], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(arm.joint(1).value(np.array([1.0, 2.0, 3.0])), [2.0])
    np.testing.assert_array_equal(arm.cart_position().value(np.array([1.0, 2.0, 3.0])), [1.0])


def test_end_effector_jacobian_singular_when_stretched(arm, rng):
    """The arm part of J_ee has det = L1 L2 sin(theta1 - theta2): singular at theta1 = theta2."""
    q, _ = random_states(rng, K)
    J = arm.end_effector().jacobian(q)[:, :, 1:]
    np.testing.assert_allclose(np.linalg.det(J), arm.L1 * arm.L2 * np.sin(q[:, 1] - q[:, 2]), rtol=0, atol=1e-12)
    qs, _ = singular_states(rng, 20)
    assert np.abs(np.linalg.det(arm.end_effector().jacobian(qs)[:, :, 1:])).max() < 1e-15


@pytest.mark.parametrize("complex_step, tol", [(True, 1e-7), (False, 1e-5)])
def test_generic_output_fallbacks_match_closed_form(arm, rng, complex_step, tol):
    """Output(h, dim) without jacobian / jdot_dq: complex-step (default) or central differences.

    Jacobian error < 1e-7 in both modes. Jdot dq, relative to its natural size
    L1 dth1^2 + L2 dth2^2 (the components are sums of those two terms times sines and cosines):
    < 1e-7 with complex step; < 1e-5 with central differences (a second difference of h with a
    step of about 1e-3 / |dq| reaches about 1e-7, so 1e-5 leaves a wide margin).
    """
    ee = arm.end_effector()
    generic = Output(ee.h, 2, complex_step=complex_step, name="ee_generic")
    q, dq = random_states(rng, K)
    assert rel(generic.jacobian(q), ee.jacobian(q)).max() < 1e-7
    size = arm.L1 * dq[:, 1] ** 2 + arm.L2 * dq[:, 2] ** 2
    err = max(np.linalg.norm(generic.jdot_dq(q[k], dq[k]) - ee.jdot_dq(q[k], dq[k])) / size[k] for k in range(K))
    assert err < tol, f"fallback Jdot dq relative error {err:.2e}"


def test_generic_output_fallback_is_batched(arm, rng):
    ee = arm.end_effector()
    generic = Output(ee.h, 2)
    q, dq = random_states(rng, 50)
    assert rel(generic.jdot_dq(q, dq), ee.jdot_dq(q, dq)).max() < 1e-7


@pytest.mark.parametrize("kwargs, field", [(dict(h=None, dim=1), "bad.h"), (dict(h=lambda q: q, dim=0), "bad.dim")])
def test_output_rejects_bad_spec(kwargs, field):
    with pytest.raises(SpecError) as info:
        Output(name="bad", **kwargs)
    assert info.value.field == field
