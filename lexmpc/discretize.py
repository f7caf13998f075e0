"""Zero-order-hold discretization: x_{k+1} = Phi(x_k, u_k) by RK4, and its Jacobians.

The MPC's model and its nominal rollout use the same Phi (``substeps`` RK4 steps over one interval
with u held constant), which makes the nominal trajectory an exactly feasible point of (17).
Everything is batched over leading dimensions, so one call linearizes every stage of a horizon.
"""
from __future__ import annotations

import numpy as np

from .derivatives import jacobian
from .system import System


def rk4_zoh(system: System, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """Integrate xdot = f(x) + g(x) u over ``dt`` with u held, by ``substeps`` classical RK4 steps."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = system.xdot(x, u)
        k2 = system.xdot(x + 0.5 * h * k1, u)
        k3 = system.xdot(x + 0.5 * h * k2, u)
        k4 = system.xdot(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def rk4_zoh_jacobians(system: System, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1):
    """Phi(x, u) and its Jacobians A = dPhi/dx, B = dPhi/du, for x (..., nx) and u (..., nu).

    Complex step on the whole integrator (exact to machine precision) when the system allows it,
    central differences otherwise. Returns ``(x_next, A, B)`` with A (..., nx, nx), B (..., nx, nu).
    """
    nx = x.shape[-1]
    xu = np.concatenate([x, u], axis=-1)

    def phi(z):
        return rk4_zoh(system, z[..., :nx], z[..., nx:], dt, substeps)

    D = jacobian(phi, xu, system.complex_step)
    return rk4_zoh(system, x, u, dt, substeps), D[..., :nx], D[..., nx:]
