"""The foundation's measured figures: energy drift, strict-priority deviation, and the nominal law's
torques through the stretched-arm singularity.

    python scripts/foundation_figures.py

- energy drift: |E(t) - E(0)| over 5 s of free motion (u = 0) from q(0) of the case study with three
  velocity vectors, RK4 at 0.5 ms; with lexmpc's C and with the paper's C entry (2,3);
- strict priority: on 1,000 random states (a third of them at or within 1e-8..1e-2 of theta1 = theta2),
  the largest change of level 1's and level 2's task accelerations when the commands of the lower
  levels are replaced by random ones;
- singularity: the nominal law along a sweep theta2 - theta1 from 0.1 to -0.1 rad (through 0) with
  random velocities and set-points; the largest |u|.
"""
from __future__ import annotations

import numpy as np

from lexmpc import MinNormLaw, NullSpaceStack, load_problem
from lexmpc.model import rk4_zoh
from lexmpc.problems.cart_arm import CartArm


class PaperC(CartArm):
    """The cart-arm with the paper's Coriolis entry (2,3): dtheta1 where dtheta2 belongs."""

    def bias(self, q, dq):
        out = np.array(CartArm.bias(self, q, dq), copy=True)
        s12 = np.sin(q[..., 1] - q[..., 2])
        out[..., 1] += self.c * s12 * dq[..., 2] * (dq[..., 1] - dq[..., 2])   # c s12 (dth1 dth2 - dth2^2)
        return out


def energy_drift(system) -> float:
    q0 = np.array([0.0, np.pi / 6, np.pi / 3])
    dq0 = np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 2.0], [0.5, 0.5, 0.5]])
    x = np.hstack([np.tile(q0, (3, 1)), dq0])
    E0 = system.energy(x[:, :3], x[:, 3:])
    worst = 0.0
    with np.errstate(all="ignore"):
        for _ in range(500):
            x = rk4_zoh(system, x, np.zeros((3, 3)), 0.01, 20)
            worst = max(worst, float(np.nanmax(np.abs(system.energy(x[:, :3], x[:, 3:]) - E0))))
    return worst


def strict_priority(problem, rng, k=1000) -> float:
    arm, H = problem.system, problem.hierarchy
    worst = 0.0
    for i in range(k):
        q, dq = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3)
        if i % 3 == 0:
            q[2] = q[1] + (0.0 if i % 2 else rng.choice([-1, 1]) * 10 ** rng.uniform(-8, -2))
        Minv = np.linalg.inv(arm.mass_matrix(q))
        bias = arm.bias(q, dq)
        J = [np.vstack([t.output.jacobian(q) for t in lv]) for lv in H.levels]
        jdq = [np.concatenate([t.output.jdot_dq(q, dq) for t in lv]) for lv in H.levels]
        b = [-Jp @ Minv @ bias + d for Jp, d in zip(J, jdq)]
        stack = NullSpaceStack(Minv, J)
        a = [rng.normal(size=Jp.shape[0]) for Jp in J]
        for p in range(1, len(J)):                  # change every level below p
            a2 = a[:p] + [rng.normal(size=Jp.shape[0]) * 10 for Jp in J[p:]]
            u1, _ = stack.solve(a, b)
            u2, _ = stack.solve(a2, b)
            for i_lv in range(p):
                acc1 = J[i_lv] @ Minv @ (u1 - bias) + jdq[i_lv]
                acc2 = J[i_lv] @ Minv @ (u2 - bias) + jdq[i_lv]
                worst = max(worst, float(np.max(np.abs(acc1 - acc2))))
    return worst


def singularity_sweep(problem, rng) -> float:
    law = MinNormLaw(problem.system, problem.hierarchy)
    _, refs = problem.scenario.validated(problem.system, problem.hierarchy)
    worst = 0.0
    for offset in np.concatenate([np.linspace(0.1, -0.1, 401), [0.0, 1e-12, -1e-12, 1e-8, -1e-8]]):
        th1 = rng.uniform(-1.0, 1.0)
        x = np.array([rng.uniform(-1, 1), th1, th1 + offset, *rng.uniform(-1, 1, 3)])
        u = law.kappa(0.0, x, refs.at(rng.choice([0.0, 10.0, 20.0])))
        assert np.all(np.isfinite(u))
        worst = max(worst, float(np.max(np.abs(u))))
    return worst


def main():
    rng = np.random.default_rng(1)
    problem = load_problem("cart-arm")
    print(f"energy drift over 5 s of free motion: {energy_drift(CartArm()):.2e} J (lexmpc's C), "
          f"{energy_drift(PaperC()):.3g} J (the paper's C; nan means it blew up)")
    print(f"strict priority: largest change of a higher level's task acceleration: {strict_priority(problem, rng):.2e}")
    print(f"nominal law through theta1 = theta2: largest |u| = {singularity_sweep(problem, rng):.2f} N (N m)")


if __name__ == "__main__":
    main()
