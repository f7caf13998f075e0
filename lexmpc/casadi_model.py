"""CasADi symbolic versions of a system's state equation and of its task outputs (optional; needs casadi).

The plugin functions of lexmpc are numpy code (arrays built with ``np.zeros`` and item assignment), so
they cannot be evaluated on CasADi symbols. A plugin that wants the CasADi/IPOPT reference solver
(lexmpc/ipopt_reference.py) supplies symbolic twins through a small protocol:

* the :class:`~lexmpc.system.System` has a method or attribute ``casadi_xdot(x, u)`` taking CasADi
  column vectors x (nx) and u (nu) and returning xdot (nx), the same function as ``System.xdot``;
* every task :class:`~lexmpc.tasks.Output` has an attribute ``casadi_h(q)`` taking q (n) and
  returning y = h(q) (``dim`` entries), the same function as ``Output.value``.

:func:`mechanical_xdot` turns a symbolic M(q) and bias C(q, dq) dq + G(q) into xdot, as
``System.xdot`` does. J_i = dh_i/dq is taken by CasADi's automatic differentiation of ``casadi_h``.
Everything here builds SX expressions; the callers wrap them in ``casadi.Function`` objects once.
"""
from __future__ import annotations

from .errors import SpecError

try:                                   # casadi is optional: only the reference solver needs it
    import casadi as ca
except ImportError:                    # pragma: no cover - exercised where casadi is missing
    ca = None


def require_casadi():
    """The casadi module, or an error that says how to get it."""
    if ca is None:
        raise SpecError("casadi", "the CasADi/IPOPT reference solver needs casadi (pip install casadi)")
    return ca


def supports_casadi(system, tasks=()) -> bool:
    """True when ``system`` and every task output implement the protocol of this module."""
    return callable(getattr(system, "casadi_xdot", None)) and all(
        callable(getattr(t.output, "casadi_h", None)) for t in tasks)


def check_protocol(system, tasks) -> None:
    """Raise a :class:`SpecError` naming what is missing for the CasADi reference solver."""
    if not callable(getattr(system, "casadi_xdot", None)):
        raise SpecError("system.casadi_xdot", f"{type(system).__name__} has no CasADi state equation "
                        "casadi_xdot(x, u) (see lexmpc/casadi_model.py)")
    for t in tasks:
        if not callable(getattr(t.output, "casadi_h", None)):
            raise SpecError(f"{t.name}.output.casadi_h", f"the output of task {t.name!r} has no CasADi "
                            "function casadi_h(q) (see lexmpc/casadi_model.py)")


def mechanical_xdot(M, bias, dq, u):
    """xdot = (dq, M^-1 (u - bias)) from symbolic M(q) (n x n) and bias = C(q, dq) dq + G(q) (n)."""
    cas = require_casadi()
    return cas.vertcat(dq, cas.solve(M, u - bias))


def xdot_expr(system, x, u):
    """The symbolic state equation of ``system`` at the symbols x (nx), u (nu), checked for size."""
    cas = require_casadi()
    check_protocol(system, ())
    out = cas.vertcat(system.casadi_xdot(x, u))
    if out.shape != (system.nx, 1):
        raise SpecError("system.casadi_xdot", f"returned shape {out.shape}, expected ({system.nx}, 1)")
    return out


def output_expr(output, q):
    """The symbolic y = h(q) of one output, checked for size (``output.dim`` entries)."""
    cas = require_casadi()
    fn = getattr(output, "casadi_h", None)
    if not callable(fn):
        raise SpecError(f"{output.name}.casadi_h", "the output has no CasADi function casadi_h(q)")
    y = cas.vertcat(fn(q))
    if y.shape != (output.dim, 1):
        raise SpecError(f"{output.name}.casadi_h", f"returned shape {y.shape}, expected ({output.dim}, 1)")
    return y


def eta_expr(system, task, x, yd, dyd):
    """eta_i(x) = (h_i(q) - y_d, J_i(q) dq - dy_d) as an SX expression (2 dim entries)."""
    cas = require_casadi()
    n = system.n
    q, dq = x[:n], x[n:]
    y = output_expr(task.output, q)
    J = cas.jacobian(y, q)
    return cas.vertcat(y - yd, cas.mtimes(J, dq) - dyd)


def clf_expr(task, eta):
    """V_i = eta^T P_eps eta with the task's RES-CLF matrix (43)."""
    cas = require_casadi()
    return cas.bilin(cas.DM(task.clf.P_eps), eta, eta)


def rk4_function(system, dt: float, substeps: int = 1, name: str = "rk4_zoh"):
    """A ``casadi.Function`` (x, u) -> x_next: ``substeps`` classical RK4 steps over ``dt`` with u held,
    the symbolic twin of :func:`lexmpc.discretize.rk4_zoh`."""
    cas = require_casadi()
    x = cas.SX.sym("x", system.nx)
    u = cas.SX.sym("u", system.nu)
    f = cas.Function("xdot", [x, u], [xdot_expr(system, x, u)])
    h = dt / substeps
    z = x
    for _ in range(int(substeps)):
        k1 = f(z, u)
        k2 = f(z + 0.5 * h * k1, u)
        k3 = f(z + 0.5 * h * k2, u)
        k4 = f(z + h * k3, u)
        z = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return cas.Function(name, [x, u], [z])


def xdot_function(system):
    """A ``casadi.Function`` (x, u) -> xdot of the system (for checks against ``System.xdot``)."""
    cas = require_casadi()
    x = cas.SX.sym("x", system.nx)
    u = cas.SX.sym("u", system.nu)
    return cas.Function("xdot", [x, u], [xdot_expr(system, x, u)])


def output_functions(system, output):
    """``casadi.Function`` objects q -> h(q) and q -> J(q) of one output (for checks)."""
    cas = require_casadi()
    q = cas.SX.sym("q", system.n)
    y = output_expr(output, q)
    return cas.Function("h", [q], [y]), cas.Function("J", [q], [cas.jacobian(y, q)])
