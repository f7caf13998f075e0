"""What a plugin system provides, and the control-affine form (52)-(53) derived from it.

A system is a fully actuated mechanical system (19) with F(x1) = I:

    M(q) ddq + C(q, dq) dq + G(q) = u,        x = (q, dq),  u in U.

A plugin subclasses :class:`System` and writes only the maths: ``mass_matrix``, ``bias``
(= C dq + G) and ``gravity``; optionally ``coriolis_matrix`` and ``energy`` (used by the tests).
All functions are *batched*: ``q`` and ``dq`` have shape ``(..., n)`` and results carry the same
leading dimensions, so the MPC can evaluate a whole horizon in one call. They must also accept
complex arrays (plain numpy maths does), which gives exact complex-step derivatives for free; a
plugin that cannot (for example a C++ library) sets ``complex_step = False`` and the layer falls
back to central finite differences, or it overrides :meth:`dynamics_jacobians` with analytic ones.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from .validate import finite_vector


class System(ABC):
    """A fully actuated mechanical system ``M(q) ddq + C(q,dq) dq + G(q) = u``."""

    #: short name, shown in logs and figures
    name: str = "system"
    #: names of the generalized coordinates (length n) and of the inputs (length n)
    coordinate_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    #: True when every function below accepts complex arrays (exact complex-step derivatives)
    complex_step: bool = True

    @property
    def n(self) -> int:
        """Number of degrees of freedom (= number of inputs, fully actuated)."""
        return len(self.coordinate_names)

    @property
    def nx(self) -> int:
        return 2 * self.n

    @property
    def nu(self) -> int:
        return self.n

    # ----- what a plugin writes -------------------------------------------------------------
    @abstractmethod
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q), shape (..., n, n), symmetric positive definite."""

    @abstractmethod
    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, dq) dq + G(q), shape (..., n)."""

    @abstractmethod
    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G(q), shape (..., n)."""

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """C(q, dq) with Mdot - 2C skew-symmetric, shape (..., n, n). Optional (tests use it)."""
        raise NotImplementedError(f"{type(self).__name__} does not provide C(q, dq)")

    def energy(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Total mechanical energy, shape (...). Optional (tests use it)."""
        raise NotImplementedError(f"{type(self).__name__} does not provide its energy")

    def input_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Box U = {u_min <= u <= u_max}; infinite entries mean unbounded."""
        return np.full(self.nu, -np.inf), np.full(self.nu, np.inf)

    # ----- what the layer derives -------------------------------------------------------------
    def forward_dynamics(self, q, dq, u) -> np.ndarray:
        """ddq = M^-1 (u - C dq - G), batched."""
        M = self.mass_matrix(q)
        rhs = u - self.bias(q, dq)
        return np.linalg.solve(M, rhs[..., None])[..., 0]

    def xdot(self, x, u) -> np.ndarray:
        """The state equation xdot = f(x) + g(x) u (52)-(53), batched over leading dimensions."""
        n = self.n
        q, dq = x[..., :n], x[..., n:]
        return np.concatenate([dq, self.forward_dynamics(q, dq, u)], axis=-1)

    def f_g(self, x) -> tuple[np.ndarray, np.ndarray]:
        """f(x) (52) and g(x) (53) of the control-affine form, for one state."""
        n = self.n
        q, dq = x[:n], x[n:]
        Minv = np.linalg.inv(self.mass_matrix(q))
        f = np.concatenate([dq, -Minv @ self.bias(q, dq)])
        g = np.vstack([np.zeros((n, n)), Minv])
        return f, g

    def check_state(self, x, field: str = "x") -> np.ndarray:
        """Validate a state vector (finite, length 2n) and return it as floats."""
        return finite_vector(field, x, self.nx)
