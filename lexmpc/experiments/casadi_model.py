"""CasADi expressions of the task quantities of a level problem, for the IPOPT reference.

The state equation's twin is the system's (:meth:`lexmpc.model.System.casadi_xdot`,
:mod:`lexmpc.model.symbolic`); each task output supplies ``casadi_h`` (:class:`lexmpc.Output`).
J_i = dh_i/dq is taken by CasADi's automatic differentiation of the output's twin.
"""

from __future__ import annotations

from typing import Any

from ..exceptions import SpecError
from ..model.symbolic import require_casadi
from ..model.system import System
from ..tasks.output import Output
from ..tasks.task import Task


def supports_casadi(system: System, tasks: list[Task] | tuple = ()) -> bool:
    """True when ``system`` and every task output have CasADi twins."""
    return system.has_casadi_model and all(not t.output.symbolic_reason(system.n) for t in tasks)


def check_protocol(system: System, tasks: list[Task]) -> None:
    """Raise a :class:`SpecError` naming what is missing for the CasADi reference solver."""
    if not system.has_casadi_model:
        raise SpecError("system.casadi_xdot", f"the equations of {type(system).__name__} do not run on CasADi "
                        f"symbols ({system.casadi_reason}); see lexmpc/model/symbolic_arrays.py")
    for t in tasks:
        why = t.output.symbolic_reason(system.n)
        if why:
            raise SpecError(f"{t.name}.output.casadi_h", f"the output of task {t.name!r} does not run on CasADi "
                            f"symbols ({why}); give it casadi_h (see lexmpc/tasks/output.py)")


def output_expr(output: Output, q: Any) -> Any:
    """The symbolic y = h(q) of one output, checked for size (``output.dim`` entries)."""
    ca = require_casadi()
    why = output.symbolic_reason(q.shape[0])
    if why:
        raise SpecError(f"{output.name}.casadi_h", f"the output does not run on CasADi symbols ({why})")
    y = ca.vertcat(output.casadi_value(q))
    if y.shape != (output.dim, 1):
        raise SpecError(f"{output.name}.casadi_h", f"returned shape {y.shape}, expected ({output.dim}, 1)")
    return y


def eta_expr(system: System, task: Task, x: Any, yd: Any, dyd: Any) -> Any:
    """eta_i(x) = (h_i(q) - y_d, J_i(q) dq - dy_d) as an SX expression (2 dim entries)."""
    ca = require_casadi()
    n = system.n
    q, dq = x[:n], x[n:]
    y = output_expr(task.output, q)
    J = ca.jacobian(y, q)
    return ca.vertcat(y - yd, ca.mtimes(J, dq) - dyd)


def clf_expr(task: Task, eta: Any) -> Any:
    """V_i = eta^T P_eps eta with the task's RES-CLF matrix (43)."""
    ca = require_casadi()
    return ca.bilin(ca.DM(task.clf.P_eps), eta, eta)


def output_functions(system: System, output: Output) -> tuple[Any, Any]:
    """``casadi.Function`` objects q -> h(q) and q -> J(q) of one output (for checks)."""
    ca = require_casadi()
    q = ca.SX.sym("q", system.n)
    y = output_expr(output, q)
    return ca.Function("h", [q], [y]), ca.Function("J", [q], [ca.jacobian(y, q)])
