"""Compiled dynamics of large models as called blocks, not one inlined expression.

Inlining a 7-DOF robot's forward dynamics (RNEA-based M and bias, a symbolic 7 x 7 solve) into an
RK4 interval and differentiating the whole by AD gives hundreds of thousands of CasADi instructions
(docs/realtime.md: 280,712 for one interval with its Jacobian, 562 s of gcc). Here the dynamics
stay two SX functions, called by small MX functions (generated C calls them, nothing is copied):

    fd  (x, u) -> xdot = (dq, ddq),   M(q) ddq = u - bias(q, dq)          (LDL^T solve by hand)
    fdj (x, u) -> (xdot, F_x, F_u)    with the analytic derivatives of the forward dynamics,

        d ddq / d(q, dq) = -M^-1 d RNEA(q, dq, a) / d(q, dq) |_{a = ddq},   d ddq / du = M^-1

(Carpentier and Mansard's identity: differentiate the inverse dynamics, whose derivative follows
the tree, and map it through M^-1). An RK4 interval and its Jacobians chain these through the
stages as :func:`lexmpc.model.discretization._rk4_chain` does in numpy. For the Panda fd has about
3,500 instructions and fdj 17,500 (gcc about 7 s), against Pinocchio to 1e-13
(tests/test_symbolic_blocks.py).
"""

from __future__ import annotations

from typing import Any

from .symbolic_arrays import require_casadi
from .system import System

#: forward dynamics longer than this (CasADi instructions of one xdot) compile as blocks
#: (:func:`dynamics_blocks`) rather than inlined: the teaching systems' xdot have 8-292
#: instructions, the Panda's 4,639
BLOCKS_ABOVE = 1_000


def ldl_solve(M: Any, B: Any) -> Any:
    """X with M X = B for a symmetric positive definite SX matrix M (n x n), by M = L D L^T.

    About n^3 / 6 + n^2 per column of B multiplications: a 7 x 7 mass matrix and its 21 right-hand
    sides of :func:`dynamics_blocks` cost a fraction of CasADi's generic symbolic solve.
    """
    ca = require_casadi()
    n = M.shape[0]
    L: list[list[Any]] = [[None] * n for _ in range(n)]
    d: list[Any] = [None] * n
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k] * d[k]
        d[j] = s
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k] * d[k]
            L[i][j] = s / d[j]
    columns = []
    for c in range(B.shape[1]):
        y: list[Any] = []
        for i in range(n):                                    # L y = b
            s = B[i, c]
            for k in range(i):
                s = s - L[i][k] * y[k]
            y.append(s)
        z = [y[i] / d[i] for i in range(n)]                   # D z = y
        xs: list[Any] = [None] * n
        for i in reversed(range(n)):                          # L^T x = z
            s = z[i]
            for k in range(i + 1, n):
                s = s - L[k][i] * xs[k]
            xs[i] = s
        columns.append(ca.vertcat(*xs))
    return ca.horzcat(*columns)


def inverse_dynamics_terms(system: System, x: Any) -> tuple[Any, Any, Any, Any]:
    """(tau, a, M, bias) at the state symbol x: tau(q, dq, a) of
    :meth:`lexmpc.model.System.casadi_inverse_dynamics` on a fresh acceleration symbol a, M = d tau /
    d a (symmetrized) and bias = tau at a = 0.
    """
    ca = require_casadi()
    n = system.n
    a = ca.SX.sym("a", n)
    tau = ca.vertcat(system.casadi_inverse_dynamics(x[:n], x[n:], a))
    zero = ca.DM.zeros(n)
    M = ca.substitute(ca.jacobian(tau, a), a, zero)
    return tau, a, 0.5 * (M + M.T), ca.substitute(tau, a, zero)


def inverse_mass(M: Any, bias: Any) -> tuple[Any, Any]:
    """(M^-1 symmetrized, M^-1 bias) by one LDL^T of M."""
    ca = require_casadi()
    n = M.shape[0]
    R = ldl_solve(M, ca.horzcat(ca.SX.eye(n), bias))
    return 0.5 * (R[:, :n] + R[:, :n].T), R[:, n]


def dynamics_blocks(system: System) -> tuple[Any, Any]:
    """The SX functions ``fd`` and ``fdj`` of the module docstring for ``system``.

    The inverse dynamics are :meth:`lexmpc.model.System.casadi_inverse_dynamics` (the RNEA for a
    robot from URDF, M(q) ddq + bias otherwise), M its derivative in ddq.
    """
    ca = require_casadi()
    n, nx = system.n, system.nx
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", system.nu)
    tau, a, M, bias = inverse_dynamics_terms(system, x)
    ddq = ldl_solve(M, u - bias)
    xdot = ca.vertcat(x[n:], ddq)
    fd = ca.Function("fd", [x, u], [xdot])
    D = ca.substitute(ca.jacobian(tau, x), a, ddq)             # d RNEA / d(q, dq) at a = ddq
    R = ldl_solve(M, ca.horzcat(-D, ca.SX.eye(n)))            # [d ddq/dq, d ddq/d dq, M^-1]
    Fx = ca.vertcat(ca.horzcat(ca.SX.zeros(n, n), ca.SX.eye(n)), R[:, :nx])
    Fu = ca.vertcat(ca.SX.zeros(n, system.nu), R[:, nx:])
    fdj = ca.Function("fdj", [x, u], [xdot, ca.densify(Fx), ca.densify(Fu)])
    return fd, fdj


def inverse_mass_and_drift(system: System) -> Any:
    """The SX function ``model_terms`` x -> (M^-1, M^-1 (C dq + G)) (LDL^T of M; what the joint
    limits' barrier rows read, lexmpc/limits/joint_limits.py).
    """
    ca = require_casadi()
    x = ca.SX.sym("x", system.nx)
    _, _, M, bias = inverse_dynamics_terms(system, x)
    Minv, drift = inverse_mass(M, bias)
    return ca.Function("model_terms", [x], [ca.densify(Minv), ca.densify(drift)])


def rk4_blocks(fd: Any, fdj: Any, nx: int, nu: int, h: float, substeps: int) -> tuple[Any, Any]:
    """MX functions ``phi`` (x, u) -> x+ and ``phi_jac`` (x, u) -> (x+, A, B) of ``substeps`` RK4
    steps over h with u held, calling ``fd`` and ``fdj`` (the chain rule of
    :func:`lexmpc.model.discretization._rk4_chain`: dk_s = F_x(z_s) dz_s + F_u(z_s) du).
    """
    ca = require_casadi()
    x, u = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
    dt = h / substeps
    z = x
    for _ in range(substeps):
        k1 = fd(z, u)
        k2 = fd(z + 0.5 * dt * k1, u)
        k3 = fd(z + 0.5 * dt * k2, u)
        k4 = fd(z + dt * k3, u)
        z = z + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    phi = ca.Function("phi", [x, u], [z])
    z, A, B = x, ca.MX.eye(nx), ca.MX.zeros(nx, nu)
    w = (1.0, 2.0, 2.0, 1.0)
    for _ in range(substeps):
        k, Fx, Fu = fdj(z, u)
        ks, Kx, Ku = [k], [Fx], [Fu]
        for c in (0.5, 0.5, 1.0):                              # z_s = z + c dt k_{s-1}
            k, Fx, Fu = fdj(z + (c * dt) * ks[-1], u)
            ks.append(k)
            Kx.append(Fx + (c * dt) * ca.mtimes(Fx, Kx[-1]))
            Ku.append(Fu + (c * dt) * ca.mtimes(Fx, Ku[-1]))
        z = z + (dt / 6.0) * sum((wi * ki for wi, ki in zip(w, ks)), ca.MX.zeros(nx))
        A_step = ca.MX.eye(nx) + (dt / 6.0) * sum((wi * Ki for wi, Ki in zip(w, Kx)), ca.MX.zeros(nx, nx))
        B_step = (dt / 6.0) * sum((wi * Ki for wi, Ki in zip(w, Ku)), ca.MX.zeros(nx, nu))
        A, B = ca.mtimes(A_step, A), ca.mtimes(A_step, B) + B_step
    phi_jac = ca.Function("phi_jac", [x, u], [z, A, B])
    return phi, phi_jac
