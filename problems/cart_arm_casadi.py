"""CasADi twins of the cart-arm's state equation and task outputs, for the IPOPT reference solver.

The same formulas as problems/cart_arm.py, written with CasADi operations (see that module's
docstring; angles from the upward vertical, a = m1 l1 + m2 L1, b = m2 l2, c = m2 L1 l2):

    M(q)         = [[M11, a cos th1, b cos th2], [a cos th1, M22, c cos(th1 - th2)],
                    [b cos th2, c cos(th1 - th2), M33]]
    C(q, dq) dq  = (-a sin th1 dth1^2 - b sin th2 dth2^2,  c sin(th1 - th2) dth2^2,
                    -c sin(th1 - th2) dth1^2)           (the corrected Coriolis entry (2,3))
    G(q)         = (0, -a g sin th1, -b g sin th2)

and the outputs cart p, end effector (p + L1 sin th1 + L2 sin th2, hc + L1 cos th1 + L2 cos th2)
and the joints q_k. :func:`install` attaches them to a built problem (this module defines no plugin;
casadi is imported only when the functions are called, so problem discovery does not need it).
"""
from __future__ import annotations

from lexmpc.casadi_model import mechanical_xdot, require_casadi
from lexmpc.errors import SpecError

from .cart_arm import CartArm


def mass_matrix(arm: CartArm, q):
    ca = require_casadi()
    th1, th2 = q[1], q[2]
    m01, m02, m12 = arm.a * ca.cos(th1), arm.b * ca.cos(th2), arm.c * ca.cos(th1 - th2)
    return ca.vertcat(ca.horzcat(arm.M11, m01, m02),
                      ca.horzcat(m01, arm.M22, m12),
                      ca.horzcat(m02, m12, arm.M33))


def bias(arm: CartArm, q, dq):
    """C(q, dq) dq + G(q)."""
    ca = require_casadi()
    th1, th2, w1, w2 = q[1], q[2], dq[1], dq[2]
    s12 = ca.sin(th1 - th2)
    return ca.vertcat(-arm.a * ca.sin(th1) * w1**2 - arm.b * ca.sin(th2) * w2**2,
                      -arm.a * arm.g * ca.sin(th1) + arm.c * s12 * w2**2,
                      -arm.b * arm.g * ca.sin(th2) - arm.c * s12 * w1**2)


def xdot(arm: CartArm, x, u):
    q, dq = x[0:3], x[3:6]
    return mechanical_xdot(mass_matrix(arm, q), bias(arm, q, dq), dq, u)


def cart_h(q):
    return q[0]


def end_effector_h(arm: CartArm, q):
    ca = require_casadi()
    p, t1, t2 = q[0], q[1], q[2]
    return ca.vertcat(p + arm.L1 * ca.sin(t1) + arm.L2 * ca.sin(t2),
                      arm.hc + arm.L1 * ca.cos(t1) + arm.L2 * ca.cos(t2))


def install(problem) -> None:
    """Attach ``casadi_xdot`` to the problem's CartArm and ``casadi_h`` to its task outputs.

    Outputs are recognized by the names CartArm gives them: ``cart``, ``ee`` and the coordinate
    names (``p``, ``theta1``, ``theta2``) of :meth:`CartArm.joint`. Idempotent.
    """
    arm = problem.system
    if not isinstance(arm, CartArm):
        raise SpecError("system", f"expected a CartArm, got {type(arm).__name__}")
    arm.casadi_xdot = lambda x, u: xdot(arm, x, u)
    for task in problem.hierarchy.tasks:
        install_output(arm, task.output)


def install_output(arm: CartArm, output) -> None:
    name = output.name
    if name == "cart":
        output.casadi_h = cart_h
    elif name == "ee":
        output.casadi_h = lambda q: end_effector_h(arm, q)
    elif name in arm.coordinate_names:
        k = arm.coordinate_names.index(name)
        output.casadi_h = lambda q, k=k: q[k]
    else:
        raise SpecError(f"{name}.casadi_h", "not a cart-arm output (cart, ee or a joint)")
