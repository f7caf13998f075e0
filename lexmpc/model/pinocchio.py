"""Robots from URDF through Pinocchio (the optional extra ``pin``): dynamics and analytic derivatives.

A :class:`PinocchioSystem` wraps a ``pinocchio.Model`` whose joints are all one-degree-of-freedom
(revolute or prismatic, so nq = nv = n). Pinocchio's algorithms give every quantity the layer needs:

    M(q)               crba                        bias = C dq + G    nonLinearEffects (RNEA, ddq = 0)
    G(q)               computeGeneralizedGravity   ddq                aba
    d ddq / d(q,dq,u)  computeABADerivatives (analytic), used for A = dPhi/dx, B = dPhi/du of the SQP

Task outputs for such robots (frame position and orientation, centre of mass) are task kinds of
:mod:`lexmpc.tasks.frames`; the posture is :class:`lexmpc.tasks.Posture`. Pinocchio works on one
real state at a time, so the batched interface of :class:`lexmpc.model.System` loops over the
leading dimensions, and ``complex_step`` is False: no derivative of the layer falls back to complex
steps through C++.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from ..exceptions import MissingExtraError, SpecError, did_you_mean
from ..validation import finite_vector
from .system import System


def import_pinocchio() -> Any:
    """The ``pinocchio`` module, or a :class:`MissingExtraError` that says how to install it."""
    try:
        import pinocchio
    except ImportError:           # pragma: no cover - depends on the environment
        raise MissingExtraError("pinocchio", "pin", "a robot from URDF") from None
    return pinocchio


def each_state(fun: Callable, *arrays: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Apply ``fun`` (one state -> array of ``shape``) over the leading dimensions of ``arrays``."""
    arrays = tuple(np.asarray(a, float) for a in arrays)
    lead = arrays[0].shape[:-1]
    out = np.empty(lead + shape)
    for idx in np.ndindex(*lead):
        out[idx] = fun(*(a[idx] for a in arrays))
    return out


class PinocchioSystem(System):
    """A fully actuated robot ``M(q) ddq + C(q,dq) dq + G(q) = u`` described by a Pinocchio model.

    Args:
        model: a ``pinocchio.Model`` whose joints all have one degree of freedom.
        name: the system's name.
        u_max: input bounds (default: the model's effort limits; 0 there means none).
    """

    complex_step = False

    def __init__(self, model: Any, name: str = "urdf", u_max: Any = None):
        pin = import_pinocchio()
        self.pin, self.model, self.name = pin, model, name
        #: where the model came from, for drawing it with its meshes (lexmpc animate): the URDF (a path or
        #: its text) and the locked joints; None for a model built otherwise
        self.urdf: str | None = None
        self.locked: dict[str, float] = {}
        if model.nq != model.nv:
            raise SpecError("urdf.joints", f"every joint must have one degree of freedom (revolute or prismatic); "
                            f"this model has nq = {model.nq} != nv = {model.nv}. Lock or replace the other joints")
        self.data = model.createData()
        self.coordinate_names = tuple(model.names[1:])
        self.input_names = tuple(f"u_{j}" for j in self.coordinate_names)
        limit = np.asarray(model.effortLimit, float) if u_max is None else \
            np.broadcast_to(np.asarray(u_max, float), (model.nv,)).copy()
        # URDFs write 0 (or nothing) for "no effort limit"
        self.set_input_bounds(np.where(limit > 0, limit, np.inf))

    # ----- construction ---------------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, urdf: str, name: str = "urdf", locked: dict | None = None, gravity: Any = None,
                  u_max: Any = None) -> PinocchioSystem:
        """Load a URDF and lock some of its joints.

        Args:
            urdf: a file path, or the XML text itself.
            name: the system's name.
            locked: {joint name: position} of joints to lock (removed from q).
            gravity: a 3-vector replacing Pinocchio's default (0, 0, -9.81).
            u_max: input bounds replacing the URDF's effort limits.

        Returns:
            The robot.
        """
        pin = import_pinocchio()
        text = str(urdf)
        model = pin.buildModelFromXML(text) if text.lstrip().startswith("<") else pin.buildModelFromUrdf(text)
        if locked:
            ids, q_ref = [], pin.neutral(model)
            for joint, value in locked.items():
                if not model.existJointName(joint):
                    raise SpecError("locked", f"unknown joint {joint!r}{did_you_mean(joint, model.names[1:])}; "
                                              f"joints: {', '.join(model.names[1:])}")
                jid = model.getJointId(joint)
                ids.append(jid)
                q_ref[model.joints[jid].idx_q] = float(value)
            model = pin.buildReducedModel(model, ids, q_ref)
        if gravity is not None:
            model.gravity.linear = finite_vector("gravity", gravity, 3)
        robot = cls(model, name=name, u_max=u_max)
        robot.urdf, robot.locked = text, {j: float(v) for j, v in (locked or {}).items()}
        return robot

    def set_armature(self, armature: Any) -> None:
        """Set the reflected rotor inertia per joint: Pinocchio adds it to the diagonal of M (crba, aba).

        Args:
            armature: [kg m^2], a number or n numbers, finite and >= 0.

        Raises:
            SpecError: a negative or non-finite value.
        """
        value = np.broadcast_to(np.asarray(armature, float), (self.n,)).copy()
        if not np.all(np.isfinite(value)) or np.any(value < 0):
            raise SpecError("armature", f"must be finite and >= 0, got {value.tolist()}")
        self.model.armature = value
        self.data = self.model.createData()

    def frame_id(self, frame: str) -> int:
        """Pinocchio's index of a frame.

        Args:
            frame: the frame's name in the URDF (a link or a joint).

        Returns:
            The frame's index in the model.

        Raises:
            SpecError: an unknown name (the message lists the frames).
        """
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise SpecError("frame", f"unknown frame {frame!r}{did_you_mean(frame, names)}; frames: {', '.join(names)}")
        return self.model.getFrameId(frame)

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The joint limits of the URDF.

        Returns:
            ``(q_min, q_max, dq_max)``, each of shape (n,), infinite where the URDF gives none.
        """
        lo, hi = np.asarray(self.model.lowerPositionLimit, float), np.asarray(self.model.upperPositionLimit, float)
        vmax = np.asarray(self.model.velocityLimit, float)
        none = ~(hi > lo) | (np.abs(lo) > 1e10) | (np.abs(hi) > 1e10)
        return np.where(none, -np.inf, lo), np.where(none, np.inf, hi), np.where(vmax > 0, vmax, np.inf)

    def update_kinematics(self, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        """Update the frame placements and joint Jacobians at q (with dq also the frame accelerations at ddq = 0).

        Args:
            q: generalized coordinates, shape (n,).
            dq: generalized velocities, shape (n,), or None.
        """
        pin = self.pin
        if dq is None:
            pin.forwardKinematics(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q, dq, np.zeros(self.n))
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    # ----- dynamics -------------------------------------------------------------------------------
    def mass_matrix(self, q):
        """M(q) of (19) by the composite rigid-body algorithm (crba).

        Args:
            q (np.ndarray): generalized coordinates, shape (..., n).

        Returns:
            (np.ndarray): M(q), shape (..., n, n).
        """
        def one(qi):
            M = self.pin.crba(self.model, self.data, qi)
            return np.triu(M) + np.triu(M, 1).T          # crba may fill the upper triangle only
        return each_state(one, q, shape=(self.n, self.n))

    def bias(self, q, dq):
        """C dq + G of (19) by nonLinearEffects (RNEA at ddq = 0).

        Args:
            q (np.ndarray): generalized coordinates, shape (..., n).
            dq (np.ndarray): generalized velocities, shape (..., n).

        Returns:
            (np.ndarray): C(q, dq) dq + G(q), shape (..., n).
        """
        return each_state(lambda qi, vi: self.pin.nonLinearEffects(self.model, self.data, qi, vi), q, dq,
                          shape=(self.n,))

    def gravity(self, q):
        """G(q) of (19) by computeGeneralizedGravity.

        Args:
            q (np.ndarray): generalized coordinates, shape (..., n).

        Returns:
            (np.ndarray): G(q), shape (..., n).
        """
        return each_state(lambda qi: self.pin.computeGeneralizedGravity(self.model, self.data, qi), q, shape=(self.n,))

    def coriolis_matrix(self, q, dq):
        """C(q, dq) of (19) by computeCoriolisMatrix.

        Args:
            q (np.ndarray): generalized coordinates, shape (..., n).
            dq (np.ndarray): generalized velocities, shape (..., n).

        Returns:
            (np.ndarray): C(q, dq), shape (..., n, n).
        """
        return each_state(lambda qi, vi: self.pin.computeCoriolisMatrix(self.model, self.data, qi, vi), q, dq,
                     shape=(self.n, self.n))

    def energy(self, q, dq):
        """Kinetic plus potential energy.

        Args:
            q (np.ndarray): generalized coordinates, shape (..., n).
            dq (np.ndarray): generalized velocities, shape (..., n).

        Returns:
            (np.ndarray): the energy [J], shape (...).
        """
        pin = self.pin

        def one(qi, vi):
            return pin.computeKineticEnergy(self.model, self.data, qi, vi) + \
                pin.computePotentialEnergy(self.model, self.data, qi)
        return each_state(one, q, dq, shape=())

    def forward_dynamics(self, q, dq, u):
        """The accelerations ddq of (19b) by the articulated-body algorithm (aba).

        Args:
            q (np.ndarray): generalized coordinates, shape (..., n).
            dq (np.ndarray): generalized velocities, shape (..., n).
            u (np.ndarray): inputs, shape (..., n).

        Returns:
            (np.ndarray): ddq, shape (..., n).
        """
        return each_state(lambda qi, vi, ui: self.pin.aba(self.model, self.data, qi, vi, ui), q, dq, u, shape=(self.n,))

    def forward_dynamics_floats(self, q, dq, u):
        """Ddq of one state by aba, called directly (the RK4 of one state skips ``each_state``'s loop).

        Args:
            q (Sequence[float]): generalized coordinates, n floats.
            dq (Sequence[float]): generalized velocities, n floats.
            u (Sequence[float]): inputs, n floats.

        Returns:
            (list[float]): ddq, n floats.
        """
        return self.pin.aba(self.model, self.data, np.array(q), np.array(dq), np.array(u)).tolist()

    def casadi_xdot(self, x: Any, u: Any) -> Any:
        """(dq, M^-1 (u - C dq - G)) on CasADi symbols, by the RNEA over the model's data
        (lexmpc/model/pinocchio_symbolic.py; pip's Pinocchio has no CasADi bindings).

        Args:
            x: the state, a CasADi symbol of nx entries.
            u: the input, a CasADi symbol of nu entries.

        Returns:
            xdot, a CasADi expression of nx entries.
        """
        return self.symbolic().xdot(x, u)

    def casadi_inverse_dynamics(self, q: Any, dq: Any, ddq: Any) -> Any:
        """:meth:`lexmpc.model.system.System.casadi_inverse_dynamics` as the RNEA over the model's data
        plus the armature's torque (lexmpc/model/pinocchio_symbolic.py).
        """
        import casadi as ca
        armature = ca.DM(np.asarray(self.model.armature, float))
        return self.symbolic().rnea(q, dq, ddq) + armature * ddq

    def symbolic(self) -> Any:
        """The model on CasADi symbols (built once, then kept).

        Returns:
            The :class:`lexmpc.model.pinocchio_symbolic.SymbolicRobot` of this model.
        """
        robot = self.__dict__.get("_symbolic")
        if robot is None:
            from .pinocchio_symbolic import SymbolicRobot
            robot = self.__dict__["_symbolic"] = SymbolicRobot(self.model)
        return robot

    def xdot_jacobians(self, x, u):
        """(xdot, d xdot/dx, d xdot/du) with Pinocchio's analytic ABA derivatives, batched:

        d xdot/dx = [[0, I], [d ddq/dq, d ddq/d dq]],   d xdot/du = [[0], [M^-1]]

        Args:
            x (np.ndarray): states, shape (..., nx).
            u (np.ndarray): inputs, shape (..., nu).

        Returns:
            (tuple[np.ndarray, np.ndarray, np.ndarray]): ``(xdot, Fx, Fu)`` of shapes (..., nx),
                (..., nx, nx), (..., nx, nu).
        """
        n = self.n
        x, u = np.asarray(x, float), np.asarray(u, float)
        lead = x.shape[:-1]
        f = np.empty(lead + (2 * n,))
        A = np.zeros(lead + (2 * n, 2 * n))
        B = np.zeros(lead + (2 * n, n))
        for idx in np.ndindex(*lead):
            q, v = x[idx][:n], x[idx][n:]
            d_q, d_v, d_u = self.pin.computeABADerivatives(self.model, self.data, q, v, u[idx])
            f[idx + (slice(0, n),)] = v
            f[idx + (slice(n, None),)] = self.data.ddq
            A[idx][:n, n:] = np.eye(n)
            A[idx][n:, :n], A[idx][n:, n:] = d_q, d_v
            B[idx][n:] = np.triu(d_u) + np.triu(d_u, 1).T
        return f, A, B

