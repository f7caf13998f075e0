"""Zero-order-hold discretization: x_{k+1} = Phi(x_k, u_k) by RK4, and its Jacobians.

The MPC's model and its nominal rollout use the same Phi (``substeps`` RK4 steps over one interval
with u held constant), which makes the nominal trajectory an exactly feasible point of (17).
Everything is batched over leading dimensions, so one call linearizes every stage of a horizon.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .derivatives import jacobian
from .system import System


def rk4_zoh(system: System, x: np.ndarray, u: np.ndarray, dt: float, substeps: int = 1) -> np.ndarray:
    """Integrate xdot = f(x) + g(x) u over ``dt`` with u held, by ``substeps`` classical RK4 steps.

    A system with its own :meth:`~lexmpc.model.System.forward_dynamics_floats` has one real state
    integrated on plain floats: the same arithmetic, without numpy's per-call cost.

    Args:
        system: the model.
        x: state(s), shape (..., nx).
        u: input(s) held over the interval, shape (..., nu).
        dt: the interval [s].
        substeps: RK4 steps over the interval.

    Returns:
        The state(s) at the end of the interval, shape (..., nx).
    """
    if system.has_float_dynamics and x.ndim == 1 and x.dtype.kind == "f" and np.asarray(u).dtype.kind == "f":
        return np.array(_rk4_floats(system.forward_dynamics_floats, x.tolist(), np.asarray(u).tolist(),
                                    dt, substeps))
    h = dt / substeps
    for _ in range(substeps):
        k1 = system.xdot(x, u)
        k2 = system.xdot(x + 0.5 * h * k1, u)
        k3 = system.xdot(x + 0.5 * h * k2, u)
        k4 = system.xdot(x + h * k3, u)
        x = x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def _rk4_floats(ddq: Callable, x: list, u: list, dt: float, substeps: int) -> list:
    """The RK4 steps of :func:`rk4_zoh` on Python lists (one state)."""
    n = len(x) // 2
    h = dt / substeps

    def f(z: list) -> list:
        return z[n:] + list(ddq(z[:n], z[n:], u))

    for _ in range(substeps):
        k1 = f(x)
        k2 = f([a + 0.5 * h * b for a, b in zip(x, k1)])
        k3 = f([a + 0.5 * h * b for a, b in zip(x, k2)])
        k4 = f([a + h * b for a, b in zip(x, k3)])
        x = [a + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
    return x


def rk4_zoh_jacobians(system: System, x: np.ndarray, u: np.ndarray, dt: float,
                      substeps: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Phi(x, u) and its Jacobians A = dPhi/dx, B = dPhi/du.

    A system with analytic :meth:`~lexmpc.model.System.xdot_jacobians` has them chained through the
    RK4 stages (:func:`_rk4_chain`); otherwise complex step on the whole integrator (exact to machine
    precision) when the system allows it, central differences last.

    Args:
        system: the model.
        x: state(s), shape (..., nx).
        u: input(s), shape (..., nu).
        dt: the interval [s].
        substeps: RK4 steps over the interval.

    Returns:
        ``(x_next, A, B)`` with A (..., nx, nx) and B (..., nx, nu).
    """
    if system.has_analytic_jacobians:
        return _rk4_chain(system.xdot_jacobians, np.asarray(x, float), np.asarray(u, float), dt, substeps)
    nx = x.shape[-1]
    xu = np.concatenate([x, u], axis=-1)

    def phi(z: np.ndarray) -> np.ndarray:
        return rk4_zoh(system, z[..., :nx], z[..., nx:], dt, substeps)

    D = jacobian(phi, xu, system.complex_step)
    return rk4_zoh(system, x, u, dt, substeps), D[..., :nx], D[..., nx:]


def _rk4_chain(xdot_jacobians: Callable, x: np.ndarray, u: np.ndarray, dt: float,
               substeps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """RK4 with its Jacobians by the chain rule through the stages.

    With z_1 = x, z_2 = x + h/2 k_1, z_3 = x + h/2 k_2, z_4 = x + h k_3 and k_s = F(z_s, u):

        dk_s = F_x(z_s) dz_s + F_u(z_s) du,    x+ = x + h/6 (k_1 + 2 k_2 + 2 k_3 + k_4)

    and the substeps compose as A <- A_step A, B <- A_step B + B_step.
    """
    nx = x.shape[-1]
    eye = np.eye(nx)
    h = dt / substeps
    A = np.broadcast_to(eye, x.shape[:-1] + (nx, nx)).copy()
    B = np.zeros(x.shape[:-1] + (nx, u.shape[-1]))
    for _ in range(substeps):
        k, Fx, Fu = xdot_jacobians(x, u)
        ks, Kx, Ku = [k], [Fx], [Fu]
        for c in (0.5, 0.5, 1.0):                     # z_s = x + c h k_{s-1}
            k, Fx, Fu = xdot_jacobians(x + (c * h) * ks[-1], u)
            ks.append(k)
            Kx.append(Fx + (c * h) * (Fx @ Kx[-1]))
            Ku.append(Fu + (c * h) * (Fx @ Ku[-1]))
        w = (1.0, 2.0, 2.0, 1.0)
        x = x + (h / 6.0) * sum(wi * k for wi, k in zip(w, ks))
        A_step = eye + (h / 6.0) * sum(wi * K for wi, K in zip(w, Kx))
        B_step = (h / 6.0) * sum(wi * K for wi, K in zip(w, Ku))
        A, B = A_step @ A, A_step @ B + B_step
    return x, A, B
