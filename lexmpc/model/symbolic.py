"""CasADi symbolic state equations (optional extra ``fast``; needs casadi).

A system's own numpy equations (:meth:`lexmpc.model.System.mass_matrix`, :meth:`~System.bias`) are
evaluated on symbols (lexmpc/model/symbolic_arrays.py): :meth:`System.casadi_xdot` does it by default,
and :func:`mechanical_xdot` turns the symbolic M(q) and bias C(q, dq) dq + G(q) into xdot, as
:meth:`System.xdot` does. A system whose equations cannot run on symbols (a C++ library) may write
``casadi_xdot`` itself. Everything here builds SX expressions; callers wrap them in
``casadi.Function`` objects once. casadi is imported when first needed.
"""

from __future__ import annotations

from typing import Any

from ..exceptions import SpecError
from .symbolic_arrays import mechanical_xdot, require_casadi
from .system import System

__all__ = ["mechanical_xdot", "require_casadi", "rk4_function", "xdot_expr", "xdot_function"]


def xdot_expr(system: System, x: Any, u: Any) -> Any:
    """The symbolic state equation of ``system`` at the symbols x (nx), u (nu), checked for size."""
    ca = require_casadi()
    if not system.has_casadi_model:
        raise SpecError("system.casadi_xdot", f"{type(system).__name__}'s equations do not evaluate on CasADi "
                        f"symbols ({system.casadi_reason}); see lexmpc/model/symbolic_arrays.py")
    out = ca.vertcat(system.casadi_xdot(x, u))
    if out.shape != (system.nx, 1):
        raise SpecError("system.casadi_xdot", f"returned shape {out.shape}, expected ({system.nx}, 1)")
    return out


def rk4_function(system: System, dt: float, substeps: int = 1, name: str = "rk4_zoh") -> Any:
    """A ``casadi.Function`` (x, u) -> x_next: ``substeps`` classical RK4 steps over ``dt`` with u
    held, the symbolic twin of :func:`lexmpc.model.rk4_zoh`.
    """
    ca = require_casadi()
    x = ca.SX.sym("x", system.nx)
    u = ca.SX.sym("u", system.nu)
    f = ca.Function("xdot", [x, u], [xdot_expr(system, x, u)])
    h = dt / substeps
    z = x
    for _ in range(int(substeps)):
        k1 = f(z, u)
        k2 = f(z + 0.5 * h * k1, u)
        k3 = f(z + 0.5 * h * k2, u)
        k4 = f(z + h * k3, u)
        z = z + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return ca.Function(name, [x, u], [z])


def xdot_function(system: System) -> Any:
    """A ``casadi.Function`` (x, u) -> xdot of the system (for checks against ``System.xdot``)."""
    ca = require_casadi()
    x = ca.SX.sym("x", system.nx)
    u = ca.SX.sym("u", system.nu)
    return ca.Function("xdot", [x, u], [xdot_expr(system, x, u)])
