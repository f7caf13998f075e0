"""Free motion (u = 0) conserves energy with the library's C; the paper's C gains tens of joules."""
import numpy as np
from helpers import make_paper_arm

from lexmpc.model.discretization import rk4_zoh
from lexmpc.problems.cart_arm import CartArm

Q0 = np.array([0.0, np.pi / 6, np.pi / 3])                 # default initial configuration (64)
DQ0 = np.array([[0.0, 1.0, 1.0], [0.0, 0.0, 2.0], [0.5, 0.5, 0.5]])   # some nonzero velocities
DT, SUBSTEPS, STEPS = 0.01, 20, 500                           # RK4 step 5e-4 s, 5 s in all


def free_motion(system):
    """Energy error |E(t) - E(0)| at every 0.01 s over 5 s, for the three initial states at once."""
    x = np.hstack([np.tile(Q0, (len(DQ0), 1)), DQ0])
    u = np.zeros((len(DQ0), 3))
    E0 = system.energy(x[:, :3], x[:, 3:])
    drift = np.zeros((STEPS, len(DQ0)))
    with np.errstate(all="ignore"):
        for k in range(STEPS):
            x = rk4_zoh(system, x, u, DT, SUBSTEPS)
            drift[k] = system.energy(x[:, :3], x[:, 3:]) - E0
    return E0, drift


def test_energy_conserved_in_free_motion():
    E0, drift = free_motion(CartArm())
    assert np.all(E0 > 15.0)                                   # about 16-17 J: a real motion
    max_drift = np.abs(drift).max()
    print(f"max energy drift over 5 s: {max_drift:.3e} J")
    assert max_drift < 1e-6


def test_paper_coriolis_gains_energy():
    """The same simulation with the paper's C: the energy grows by more than 1 J (or blows up)."""
    E0, drift = free_motion(make_paper_arm())
    final = drift[-1]
    assert np.all(~np.isfinite(final) | (final > 1.0)), final
