"""RES-CLFs (43)-(46) and the pointwise min-norm law (6)/(47)."""
import numpy as np
import pytest

from lexmpc import ResClf, SpecError
from lexmpc.tasks import min_norm

SQ3 = np.sqrt(3.0)


@pytest.mark.parametrize("m", [1, 2, 3])
@pytest.mark.parametrize("eps", [0.5, 3.0, 4.0])
def test_care_solution(m, eps):
    clf = ResClf(m, eps)
    F, G, P, Q = clf.F, clf.G, clf.P, clf.Q
    np.testing.assert_array_equal(F, np.block([[np.zeros((m, m)), np.eye(m)], [np.zeros((m, 2 * m))]]))
    np.testing.assert_array_equal(G, np.vstack([np.zeros((m, m)), np.eye(m)]))
    residual = F.T @ P + P @ F - P @ G @ G.T @ P + Q                          # (45)
    assert np.abs(residual).max() < 1e-12
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-14)
    assert np.linalg.eigvalsh(P).min() > 0
    # double integrator, Q = I: P = [[sqrt3, 1], [1, sqrt3]] (x) I_m
    np.testing.assert_allclose(P, np.kron([[SQ3, 1.0], [1.0, SQ3]], np.eye(m)), rtol=0, atol=1e-12)


@pytest.mark.parametrize("eps", [0.5, 3.0, 4.0])
def test_p_eps_gamma_sigma(eps, rng):
    clf = ResClf(2, eps)
    S = np.diag([1 / eps, 1 / eps, 1.0, 1.0])
    np.testing.assert_allclose(clf.P_eps, S @ clf.P @ S, rtol=0, atol=1e-14)                    # (44)
    np.testing.assert_allclose(clf.P_eps, np.kron([[SQ3 / eps**2, 1 / eps], [1 / eps, SQ3]], np.eye(2)),
                               rtol=0, atol=1e-12)
    assert clf.gamma == pytest.approx(1.0 / (SQ3 + 1.0), rel=1e-12)   # lambda_min(I) / lambda_max(P)
    assert clf.c3 == pytest.approx(clf.gamma / eps, rel=1e-15)
    eta = rng.normal(size=(10, 4))
    V = clf.V(eta)
    np.testing.assert_allclose(V, np.einsum("ki,ij,kj->k", eta, clf.P_eps, eta), rtol=1e-14)
    np.testing.assert_allclose(clf.sigma(eta), clf.gamma / eps * V, rtol=1e-14)                 # (46)


def test_psi_terms(rng):
    clf = ResClf(2, 3.0)
    for eta in rng.normal(size=(20, 4)):
        psi0, psi1 = clf.psi(eta)
        LfV = eta @ (clf.F.T @ clf.P_eps + clf.P_eps @ clf.F) @ eta                     # (49)
        np.testing.assert_allclose(psi0, LfV + clf.sigma(eta), rtol=1e-13, atol=1e-14)  # (48)
        np.testing.assert_allclose(psi1, 2 * eta @ clf.P_eps @ clf.G, rtol=1e-13, atol=1e-14)   # (50)


@pytest.mark.parametrize("eps", [0.5, 3.0, 4.0])
def test_res_clf_property(eps, rng):
    """The RES-CLF is a CLF at rate gamma/eps for the linear task dynamics (41): the feedback
    mu = -(1/eps) G^T P S eta (S = diag(I/eps, I)) gives Vdot <= -sigma, so the min-norm mu (47)
    exists, is feasible, and is no larger than it."""
    clf = ResClf(2, eps)
    S = np.diag([1 / eps, 1 / eps, 1.0, 1.0])
    for eta in rng.normal(size=(200, 4)):
        psi0, psi1 = clf.psi(eta)
        mu_lqr = -(1 / eps) * clf.G.T @ clf.P @ S @ eta
        assert psi0 + psi1 @ mu_lqr <= 1e-12 * clf.V(eta)
        mu = min_norm(psi0, psi1)
        assert psi0 + psi1 @ mu <= 1e-12 * max(abs(psi0), 1.0)
        assert np.linalg.norm(mu) <= np.linalg.norm(mu_lqr) * (1 + 1e-12)
        # along the linear dynamics with the min-norm mu, Vdot = LfV + LgV mu <= -sigma
        Vdot = 2 * eta @ clf.P_eps @ (clf.F @ eta + clf.G @ mu)
        assert Vdot <= -clf.sigma(eta) + 1e-12 * clf.V(eta)


def test_min_norm_closed_form(rng):
    for _ in range(200):
        psi1 = rng.normal(size=3)
        psi0 = rng.normal()
        mu = min_norm(psi0, psi1)
        if psi0 <= 0:
            np.testing.assert_array_equal(mu, 0.0)            # mu = 0 is feasible, and the smallest
            continue
        np.testing.assert_allclose(mu, -psi0 * psi1 / (psi1 @ psi1), rtol=1e-14)
        assert psi0 + psi1 @ mu == pytest.approx(0.0, abs=1e-12 * psi0)   # active constraint
        assert np.linalg.norm(mu) == pytest.approx(psi0 / np.linalg.norm(psi1), rel=1e-13)
        # optimality: every feasible point psi0 + psi1^T v <= 0 has |v| >= psi0 / |psi1|
        for v in rng.normal(size=(20, 3)) * 5:
            if psi0 + psi1 @ v <= 0:
                assert np.linalg.norm(v) >= np.linalg.norm(mu) * (1 - 1e-12)


def test_min_norm_degenerate_gradient():
    np.testing.assert_array_equal(min_norm(1.0, np.zeros(2)), np.zeros(2))
    np.testing.assert_array_equal(min_norm(0.0, np.array([1.0, 2.0])), np.zeros(2))


@pytest.mark.parametrize("eps", [0.0, -1.0, np.nan, np.inf])
def test_bad_eps_raises(eps):
    with pytest.raises(SpecError) as info:
        ResClf(1, eps, field="cart")
    assert info.value.field == "cart.eps"


def test_custom_q(rng):
    A = rng.normal(size=(2, 2))
    Q = A @ A.T + 0.5 * np.eye(2)
    clf = ResClf(1, 2.0, Q=Q)
    residual = clf.F.T @ clf.P + clf.P @ clf.F - clf.P @ clf.G @ clf.G.T @ clf.P + Q
    assert np.abs(residual).max() < 1e-12
    assert clf.gamma == pytest.approx(np.linalg.eigvalsh(Q).min() / np.linalg.eigvalsh(clf.P).max(), rel=1e-14)
    with pytest.raises(SpecError) as info:
        ResClf(1, 2.0, Q=-np.eye(2), field="cart")
    assert info.value.field == "cart.Q"
