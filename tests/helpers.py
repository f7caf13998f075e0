"""Helpers shared by the tests (random states near and away from the singularity)."""
import numpy as np


def random_states(rng, k, n=3):
    """k random (q, dq): angles (and cart position) in [-pi, pi], velocities in [-3, 3]."""
    q = rng.uniform(-np.pi, np.pi, (k, n))
    dq = rng.uniform(-3.0, 3.0, (k, n))
    return q, dq


def singular_states(rng, k, offsets=None):
    """k random states with theta2 = theta1 + offset (offset 0: exactly at the stretched-arm singularity)."""
    q, dq = random_states(rng, k)
    if offsets is None:
        offsets = np.zeros(k)
    q[:, 2] = q[:, 1] + offsets
    return q, dq


def log_uniform_offsets(rng, k, lo=1e-8, hi=1e-2):
    """Signed offsets with |offset| log-uniform in [lo, hi]."""
    return rng.choice([-1.0, 1.0], k) * 10.0 ** rng.uniform(np.log10(lo), np.log10(hi), k)


def paper_coriolis(arm, q, dq):
    """The paper's C(q, dq): entry (2,3) (0-based [1, 2]) has dtheta1 where dtheta2 belongs."""
    from lexmpc.problems.cart_arm import CartArm
    C = np.array(CartArm.coriolis_matrix(arm, q, dq), copy=True)
    C[..., 1, 2] = arm.c * np.sin(q[..., 1] - q[..., 2]) * dq[..., 1]
    return C


def make_paper_arm(**kw):
    """A CartArm whose bias uses the paper's (wrong) C: bias = C_paper dq + G."""
    from lexmpc.problems.cart_arm import CartArm

    class PaperCartArm(CartArm):
        name = "cart-arm-paper-C"

        def coriolis_matrix(self, q, dq):
            return paper_coriolis(self, np.asarray(q), np.asarray(dq))

        def bias(self, q, dq):
            q, dq = np.asarray(q), np.asarray(dq)
            return np.einsum("...ij,...j->...i", self.coriolis_matrix(q, dq), dq) + self.gravity(q)

    return PaperCartArm(**kw)


def level_data(system, hierarchy, q, dq):
    """At one state: M^-1, bias, and per level the stacked J_p, Jdot_p dq and drift b_p (37)."""
    Minv = np.linalg.inv(system.mass_matrix(q))
    bias = system.bias(q, dq)
    Js, jdqs = [], []
    for level in hierarchy.levels:
        Js.append(np.vstack([t.output.jacobian(q) for t in level]))
        jdqs.append(np.concatenate([t.output.jdot_dq(q, dq) for t in level]))
    bs = [-J @ Minv @ bias + jd for J, jd in zip(Js, jdqs)]
    return Minv, bias, Js, jdqs, bs


def task_accelerations(Minv, bias, Js, jdqs, u):
    """ddy_p = J_p M^-1 (u - bias) + Jdot_p dq (24), per level."""
    return [J @ Minv @ (u - bias) + jd for J, jd in zip(Js, jdqs)]
