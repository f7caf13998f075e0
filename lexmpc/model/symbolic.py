"""CasADi symbolic twins of a system's state equation (optional extra ``bench``; needs casadi).

The plugin functions of lexmpc are numpy code (arrays built with ``np.zeros`` and item assignment),
so they cannot be evaluated on CasADi symbols. A system that wants the CasADi + IPOPT reference of
``lexmpc bench`` implements :meth:`lexmpc.model.System.casadi_xdot` (and its task outputs a
``casadi_h``, :class:`lexmpc.Output`); :func:`mechanical_xdot` turns a symbolic M(q) and bias
C(q, dq) dq + G(q) into xdot, as :meth:`System.xdot` does. Everything here builds SX expressions;
callers wrap them in ``casadi.Function`` objects once. casadi is imported when first needed.
"""

from __future__ import annotations

from typing import Any

from ..exceptions import MissingExtraError, SpecError
from .system import System


def require_casadi() -> Any:
    """The casadi module, or a :class:`MissingExtraError` that says how to get it."""
    try:
        import casadi
    except ImportError:                    # pragma: no cover - exercised where casadi is missing
        raise MissingExtraError("casadi", "bench", "the CasADi/IPOPT reference solver") from None
    return casadi


def mechanical_xdot(M: Any, bias: Any, dq: Any, u: Any) -> Any:
    """Xdot = (dq, M^-1 (u - bias)) from symbolic M(q) (n x n) and bias = C(q, dq) dq + G(q) (n)."""
    ca = require_casadi()
    return ca.vertcat(dq, ca.solve(M, u - bias))


def xdot_expr(system: System, x: Any, u: Any) -> Any:
    """The symbolic state equation of ``system`` at the symbols x (nx), u (nu), checked for size."""
    ca = require_casadi()
    if not system.has_casadi_model:
        raise SpecError("system.casadi_xdot", f"{type(system).__name__} has no CasADi state equation "
                        "casadi_xdot(x, u) (see lexmpc/model/symbolic.py)")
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
