"""What a plugin system provides, and the control-affine form (52)-(53) derived from it.

A system is a fully actuated mechanical system (19) with F(x1) = I:

    M(q) ddq + C(q, dq) dq + G(q) = u,        x = (q, dq),  u in U = {u_min <= u <= u_max}.

A plugin subclasses :class:`System` and writes only the maths: :meth:`~System.mass_matrix`,
:meth:`~System.bias` (= C dq + G) and :meth:`~System.gravity`; optionally
:meth:`~System.coriolis_matrix` and :meth:`~System.energy` (used by the tests). Every function is
*batched*: ``q`` and ``dq`` have shape ``(..., n)`` and results carry the same leading dimensions, so
the MPC evaluates a whole horizon in one call. They should also accept complex arrays (plain numpy
maths does), which gives exact complex-step derivatives; a system that cannot (a C++ library, say)
sets ``complex_step = False`` and the layer falls back to central differences.

Optional fast paths, declared here with working defaults, which a system overrides when it can do
better (the layer checks whether they are overridden, never probes for attributes):

* :meth:`~System.forward_dynamics_floats`: ddq for one state on plain Python floats (the RK4 of one
  state then skips numpy's per-call cost);
* :meth:`~System.xdot_jacobians`: analytic d xdot / dx and d xdot / du, chained through the RK4
  stages for the SQP's linearization (the default differentiates the whole integrator instead);
* :meth:`~System.casadi_xdot`: the state equation on CasADi symbols (compiled model numerics, the
  IPOPT reference); by default the system's own numpy M and bias evaluated on symbols
  (lexmpc/model/symbolic_arrays.py), so the equations are written once.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..exceptions import SpecError
from ..validation import finite_vector, float_array
from .derivatives import jacobian


def _overrides(obj: object, method: str) -> bool:
    """True when ``type(obj)`` overrides :class:`System`'s ``method``."""
    return getattr(type(obj), method) is not getattr(System, method)


class System(ABC):
    """A fully actuated mechanical system ``M(q) ddq + C(q,dq) dq + G(q) = u`` (19).

    Attributes:
        name: short name, shown in logs and figures.
        coordinate_names: names of the generalized coordinates q (length n).
        input_names: names of the inputs u (length n: fully actuated).
        complex_step: True when every function accepts complex arrays (exact derivatives).
    """

    name: str = "system"
    coordinate_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    complex_step: bool = True
    _u_min: np.ndarray | None = None
    _u_max: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of degrees of freedom (= number of inputs, fully actuated)."""
        return len(self.coordinate_names)

    @property
    def nx(self) -> int:
        """State dimension 2n."""
        return 2 * self.n

    @property
    def nu(self) -> int:
        """Input dimension n."""
        return self.n

    # ----- what a plugin writes -------------------------------------------------------------
    @abstractmethod
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """The inertia matrix M(q) of (19).

        Args:
            q: generalized coordinates, shape (..., n).

        Returns:
            M(q), shape (..., n, n), symmetric positive definite.
        """

    @abstractmethod
    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The bias C(q, dq) dq + G(q) of (19): Coriolis, centripetal and gravity forces.

        Args:
            q: generalized coordinates, shape (..., n).
            dq: generalized velocities, shape (..., n).

        Returns:
            C(q, dq) dq + G(q), shape (..., n).
        """

    @abstractmethod
    def gravity(self, q: np.ndarray) -> np.ndarray:
        """The gravity forces G(q) of (19).

        Args:
            q: generalized coordinates, shape (..., n).

        Returns:
            G(q), shape (..., n).
        """

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The Coriolis-centripetal matrix C(q, dq) of (19), with Mdot - 2C skew-symmetric. Optional (tests use it).

        Args:
            q: generalized coordinates, shape (..., n).
            dq: generalized velocities, shape (..., n).

        Returns:
            C(q, dq), shape (..., n, n).

        Raises:
            NotImplementedError: the system does not provide it.
        """
        raise NotImplementedError(f"{type(self).__name__} does not provide C(q, dq)")

    def energy(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Total mechanical energy (kinetic plus potential). Optional (tests use it).

        Args:
            q: generalized coordinates, shape (..., n).
            dq: generalized velocities, shape (..., n).

        Returns:
            The energy [J], shape (...).

        Raises:
            NotImplementedError: the system does not provide it.
        """
        raise NotImplementedError(f"{type(self).__name__} does not provide its energy")

    # ----- drawing (lexmpc animate) -------------------------------------------------------------
    #: what the first point of :meth:`skeleton` is when drawn: "pivot" (a fixed base), "cart" (a box
    #: on a horizontal rail) or "body" (a free point mass)
    skeleton_base: str = "pivot"

    def skeleton(self, q: np.ndarray) -> np.ndarray:
        """The planar stick figure at q: the joints from the base to the end effector, in the plane.

        Optional: a system that lives in a plane overrides it (``lexmpc animate`` draws the first
        point as :attr:`skeleton_base`, lines between consecutive points, a dot at each joint).

        Args:
            q: generalized coordinates, shape (..., n).

        Returns:
            Points (x, y) [m], shape (..., k, 2).
        """
        raise NotImplementedError(f"{type(self).__name__} has no planar drawing (System.skeleton)")

    @property
    def has_skeleton(self) -> bool:
        """True when :meth:`skeleton` is overridden (the system can be drawn in the plane)."""
        return _overrides(self, "skeleton")

    # ----- input bounds -----------------------------------------------------------------------
    def set_input_bounds(self, u_max: Any = None, u_min: Any = None, field: str = "u_max") -> None:
        """Set the box U = {u_min <= u <= u_max}.

        Args:
            u_max: upper bounds, a number or one per input (``inf`` or None: unbounded); > 0.
            u_min: lower bounds (default ``-u_max``); < 0.
            field: the name of ``u_max`` in error messages.
        """
        hi = self._bound(field, u_max)
        if np.any(~(hi > 0)):
            raise SpecError(field, f"must be > 0 (inf for unbounded), got {hi.tolist()}")
        lo = -hi if u_min is None else self._bound("u_min", u_min)
        if np.any(~(lo < 0)):
            raise SpecError("u_min", f"must be < 0 (-inf for unbounded), got {lo.tolist()}")
        self._u_min, self._u_max = lo, hi

    def _bound(self, field: str, value: Any) -> np.ndarray:
        if value is None:
            return np.full(self.nu, np.inf)
        arr = float_array(field, value, f"a number or {self.nu} numbers")
        try:
            return np.broadcast_to(arr, (self.nu,)).copy()
        except ValueError:
            raise SpecError(field, f"expected a number or {self.nu} numbers, got {value!r}") from None

    @property
    def u_max(self) -> np.ndarray:
        """Upper input bounds (inf: unbounded)."""
        return np.full(self.nu, np.inf) if self._u_max is None else self._u_max

    @property
    def u_min(self) -> np.ndarray:
        """Lower input bounds (-inf: unbounded)."""
        return np.full(self.nu, -np.inf) if self._u_min is None else self._u_min

    def input_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The box U as ``(u_min, u_max)``; infinite entries mean unbounded.

        Returns:
            Two arrays of shape (nu,), copies.
        """
        return self.u_min.copy(), self.u_max.copy()

    # ----- what the layer derives -------------------------------------------------------------
    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The accelerations ddq = M^-1 (u - C dq - G) of (19b), batched.

        Args:
            q: generalized coordinates, shape (..., n).
            dq: generalized velocities, shape (..., n).
            u: inputs (generalized forces), shape (..., n).

        Returns:
            ddq, shape (..., n).
        """
        M = self.mass_matrix(q)
        rhs = u - self.bias(q, dq)
        return np.linalg.solve(M, rhs[..., None])[..., 0]

    def xdot(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The state equation xdot = f(x) + g(x) u (19), (52)-(53), batched over leading dimensions.

        Args:
            x: states (q, dq), shape (..., 2n).
            u: inputs, shape (..., n).

        Returns:
            xdot = (dq, ddq), shape (..., 2n).
        """
        n = self.n
        q, dq = x[..., :n], x[..., n:]
        return np.concatenate([dq, self.forward_dynamics(q, dq, u)], axis=-1)

    def f_g(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f(x) (52) and g(x) (53) of the control-affine form, for one state.

        Args:
            x: the state (q, dq), shape (2n,).

        Returns:
            ``(f, g)`` of shapes (nx,) and (nx, nu).
        """
        n = self.n
        q, dq = x[:n], x[n:]
        Minv = np.linalg.inv(self.mass_matrix(q))
        f = np.concatenate([dq, -Minv @ self.bias(q, dq)])
        g = np.vstack([np.zeros((n, n)), Minv])
        return f, g

    def state(self, q: Any, dq: Any = None) -> np.ndarray:
        """The state x = (q, dq) (dq = 0 by default), checked.

        Args:
            q: generalized coordinates, n numbers.
            dq: generalized velocities, n numbers (default zeros).

        Returns:
            x of shape (2n,).
        """
        q = finite_vector("q", q, self.n)
        dq = np.zeros(self.n) if dq is None else finite_vector("dq", dq, self.n)
        return np.concatenate([q, dq])

    def check_state(self, x: Any, field: str = "x") -> np.ndarray:
        """Validate a state vector (finite, length 2n).

        Args:
            x: the state to check.
            field: its name in error messages.

        Returns:
            x as floats, shape (2n,).

        Raises:
            SpecError: x is not 2n finite numbers.
        """
        return finite_vector(field, x, self.nx)

    # ----- optional fast paths (override when the system can do better) ------------------------
    def forward_dynamics_floats(self, q: Sequence[float], dq: Sequence[float],
                                u: Sequence[float]) -> Sequence[float]:
        """Ddq for one real state on plain Python floats (lists in, a sequence of n floats out).

        Override it (and keep :attr:`has_float_dynamics` true) when ddq has a closed form: the RK4
        of a single state then runs on floats, without numpy's per-call cost.

        Args:
            q: generalized coordinates, n floats.
            dq: generalized velocities, n floats.
            u: inputs, n floats.

        Returns:
            ddq, n floats.
        """
        return self.forward_dynamics(np.asarray(q), np.asarray(dq), np.asarray(u)).tolist()

    @property
    def has_float_dynamics(self) -> bool:
        """True when :meth:`forward_dynamics_floats` is this system's own (overridden)."""
        return _overrides(self, "forward_dynamics_floats")

    def xdot_jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """xdot, d xdot / dx and d xdot / du, batched over leading dimensions.

        The default differentiates :meth:`xdot` (complex step, else central differences); override
        with analytic derivatives (the discretization then chains them through the RK4 stages).

        Args:
            x: states, shape (..., nx).
            u: inputs, shape (..., nu).

        Returns:
            ``(xdot, Fx, Fu)`` of shapes (..., nx), (..., nx, nx), (..., nx, nu).
        """
        nx = self.nx
        xu = np.concatenate([x, u], axis=-1)
        D = jacobian(lambda z: self.xdot(z[..., :nx], z[..., nx:]), xu, self.complex_step)
        return self.xdot(x, u), D[..., :nx], D[..., nx:]

    @property
    def has_analytic_jacobians(self) -> bool:
        """True when :meth:`xdot_jacobians` is overridden with analytic derivatives."""
        return _overrides(self, "xdot_jacobians")

    def casadi_xdot(self, x: Any, u: Any) -> Any:
        """The state equation xdot = (dq, M^-1 (u - C dq - G)) on CasADi symbols x (nx) and u (nu).

        By default :meth:`mass_matrix` and :meth:`bias` themselves run on the symbols
        (lexmpc/model/symbolic_arrays.py); override only for equations that cannot (a C++ library).

        Args:
            x: the state, a CasADi symbol of nx entries.
            u: the input, a CasADi symbol of nu entries.

        Returns:
            xdot, a CasADi expression of nx entries.
        """
        from .symbolic_arrays import evaluate, mechanical_xdot
        n = self.n
        return mechanical_xdot(evaluate(self.mass_matrix, x[:n]), evaluate(self.bias, x[:n], x[n:]), x[n:], u)

    def casadi_inverse_dynamics(self, q: Any, dq: Any, ddq: Any) -> Any:
        """Tau = M(q) ddq + C(q, dq) dq + G(q) (19) on CasADi symbols (the compiled dynamics blocks of
        large models, lexmpc/model/symbolic_blocks.py, differentiate it).

        By default :meth:`mass_matrix` and :meth:`bias` run on the symbols; a robot from URDF runs the
        RNEA.

        Args:
            q: generalized coordinates, a CasADi symbol of n entries.
            dq: generalized velocities, a CasADi symbol of n entries.
            ddq: accelerations, a CasADi symbol of n entries.

        Returns:
            tau, a CasADi expression of n entries.
        """
        import casadi as ca

        from .symbolic_arrays import evaluate
        return ca.mtimes(evaluate(self.mass_matrix, q), ddq) + evaluate(self.bias, q, dq)

    @property
    def has_casadi_model(self) -> bool:
        """True when :meth:`casadi_xdot` gives a symbolic state equation (tried once, then remembered)."""
        return not self.casadi_reason

    @property
    def casadi_reason(self) -> str:
        """Why the state equation has no symbolic form ("" when it has)."""
        cached = self.__dict__.get("_casadi_reason")
        if cached is None:
            cached = _symbolic_reason(self)
            self.__dict__["_casadi_reason"] = cached
        return cached


def _symbolic_reason(system: System) -> str:
    """"" when ``system.casadi_xdot`` builds an (nx, 1) expression on symbols, else why not."""
    try:
        import casadi as ca
    except ImportError:
        return "casadi is not installed"
    from .symbolic_arrays import AGREEMENT_TOL, agreement
    try:
        x, u = ca.SX.sym("x", system.nx), ca.SX.sym("u", system.nu)
        out = ca.vertcat(system.casadi_xdot(x, u))
        if out.shape != (system.nx, 1):
            return f"casadi_xdot returned shape {out.shape}, expected ({system.nx}, 1)"
        worst = agreement(ca.Function("xdot", [x, u], [out]), system.xdot, [system.nx, system.nu])
    except Exception as exc:          # numpy code that leaves numpy, a C++ library: no symbolic form
        return f"{type(exc).__name__}: {exc}"
    if not worst <= AGREEMENT_TOL:
        return f"the symbolic state equation differs from xdot by {worst:.1e} at random states"
    return ""
