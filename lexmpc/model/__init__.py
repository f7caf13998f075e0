"""The plant model: a :class:`System` (19), its zero-order-hold RK4 discretization and derivatives.

Robots from URDF are :class:`lexmpc.model.pinocchio.PinocchioSystem` (extra ``pin``; Pinocchio is
imported when one is built); :mod:`lexmpc.model.symbolic` holds the CasADi twins (extra ``bench``).
"""

from .derivatives import directional, jacobian
from .discretization import rk4_zoh, rk4_zoh_jacobians
from .pinocchio import PinocchioSystem
from .system import System

__all__ = ["PinocchioSystem", "System", "directional", "jacobian", "rk4_zoh", "rk4_zoh_jacobians"]
