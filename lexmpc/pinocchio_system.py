"""Robots from URDF through Pinocchio (the optional extra ``pin``): dynamics, analytic derivatives, frame tasks.

A :class:`PinocchioSystem` wraps a ``pinocchio.Model`` whose joints are all one-degree-of-freedom
(revolute or prismatic, so nq = nv = n). Pinocchio's algorithms give every quantity the layer needs:

    M(q)               crba                        bias = C dq + G    nonLinearEffects (RNEA, ddq = 0)
    G(q)               computeGeneralizedGravity   ddq                aba
    d ddq / d(q,dq,u)  computeABADerivatives (analytic), used for A = dPhi/dx, B = dPhi/du of the SQP

and the task outputs (:meth:`frame_position`, :meth:`frame_orientation`, :meth:`centre_of_mass`,
:meth:`posture`) come with analytic Jacobians and Jdot dq (frame accelerations at ddq = 0). Pinocchio
works on one real state at a time, so the batched interface of :class:`lexmpc.System` loops over the
leading dimensions, and ``complex_step`` is False: no derivative of the layer falls back to complex
steps through C++.
"""
from __future__ import annotations

import numpy as np

from .errors import SpecError
from .system import System
from .tasks import Output
from .validate import finite_vector

INSTALL_HINT = "install the extra: python3 -m pip install -e '.[pin]' (packages pin and example-robot-data)"
#: step of the central difference of the (analytic) orientation Jacobian along dq, relative to |dq|
JLOG_STEP = 1e-6


def import_pinocchio():
    """The ``pinocchio`` module, or an ImportError that says how to install it."""
    try:
        import pinocchio
    except ImportError as exc:           # pragma: no cover - depends on the environment
        raise ImportError(f"the Pinocchio plugin needs pinocchio; {INSTALL_HINT}") from exc
    return pinocchio


def _each(fun, *arrays, shape):
    """Apply ``fun`` (one state -> array of ``shape``) over the leading dimensions of ``arrays``."""
    arrays = [np.asarray(a, float) for a in arrays]
    lead = arrays[0].shape[:-1]
    out = np.empty(lead + shape)
    for idx in np.ndindex(*lead):
        out[idx] = fun(*(a[idx] for a in arrays))
    return out


class PinocchioSystem(System):
    """A fully actuated robot ``M(q) ddq + C(q,dq) dq + G(q) = u`` described by a Pinocchio model."""

    complex_step = False

    def __init__(self, model, name: str = "urdf", u_max=None):
        pin = import_pinocchio()
        self.pin, self.model, self.name = pin, model, name
        if model.nq != model.nv:
            raise SpecError("urdf.joints", f"every joint must have one degree of freedom (revolute or prismatic); "
                            f"this model has nq = {model.nq} != nv = {model.nv}. Lock or replace the other joints")
        self.data = model.createData()
        self.coordinate_names = tuple(model.names[1:])
        self.input_names = tuple(f"u_{j}" for j in self.coordinate_names)
        limit = np.asarray(model.effortLimit, float) if u_max is None else \
            np.broadcast_to(np.asarray(u_max, float), (model.nv,)).copy()
        # URDFs write 0 (or nothing) for "no effort limit"
        self.u_max = np.where(limit > 0, limit, np.inf)

    # ----- construction ---------------------------------------------------------------------------
    @classmethod
    def from_urdf(cls, urdf: str, name: str = "urdf", locked: dict | None = None, gravity=None, u_max=None):
        """Load a URDF (a file path, or the XML text itself) and lock the joints in ``locked``
        ({joint name: position}); ``gravity`` (3-vector) replaces Pinocchio's default (0, 0, -9.81)."""
        pin = import_pinocchio()
        text = str(urdf)
        model = pin.buildModelFromXML(text) if text.lstrip().startswith("<") else pin.buildModelFromUrdf(text)
        if locked:
            ids, q_ref = [], pin.neutral(model)
            for joint, value in locked.items():
                if not model.existJointName(joint):
                    raise SpecError("locked", f"unknown joint {joint!r}; joints: {', '.join(model.names[1:])}")
                jid = model.getJointId(joint)
                ids.append(jid)
                q_ref[model.joints[jid].idx_q] = float(value)
            model = pin.buildReducedModel(model, ids, q_ref)
        if gravity is not None:
            model.gravity.linear = finite_vector("gravity", gravity, 3)
        return cls(model, name=name, u_max=u_max)

    def set_armature(self, armature) -> None:
        """Reflected rotor inertia per joint [kg m^2]: Pinocchio adds it to the diagonal of M (crba, aba)."""
        value = np.broadcast_to(np.asarray(armature, float), (self.n,)).copy()
        if not np.all(np.isfinite(value)) or np.any(value < 0):
            raise SpecError("armature", f"must be finite and >= 0, got {value.tolist()}")
        self.model.armature = value
        self.data = self.model.createData()

    def frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            names = [f.name for f in self.model.frames]
            raise SpecError("frame", f"unknown frame {frame!r}; frames: {', '.join(names)}")
        return self.model.getFrameId(frame)

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_min, q_max, dq_max) from the URDF (infinite where it gives none)."""
        lo, hi = np.asarray(self.model.lowerPositionLimit, float), np.asarray(self.model.upperPositionLimit, float)
        vmax = np.asarray(self.model.velocityLimit, float)
        none = ~(hi > lo) | (np.abs(lo) > 1e10) | (np.abs(hi) > 1e10)
        return np.where(none, -np.inf, lo), np.where(none, np.inf, hi), np.where(vmax > 0, vmax, np.inf)

    # ----- dynamics -------------------------------------------------------------------------------
    def input_bounds(self):
        return -self.u_max, self.u_max.copy()

    def mass_matrix(self, q):
        def one(qi):
            M = self.pin.crba(self.model, self.data, qi)
            return np.triu(M) + np.triu(M, 1).T          # crba may fill the upper triangle only
        return _each(one, q, shape=(self.n, self.n))

    def bias(self, q, dq):
        return _each(lambda qi, vi: self.pin.nonLinearEffects(self.model, self.data, qi, vi), q, dq, shape=(self.n,))

    def gravity(self, q):
        return _each(lambda qi: self.pin.computeGeneralizedGravity(self.model, self.data, qi), q, shape=(self.n,))

    def coriolis_matrix(self, q, dq):
        return _each(lambda qi, vi: self.pin.computeCoriolisMatrix(self.model, self.data, qi, vi), q, dq,
                     shape=(self.n, self.n))

    def energy(self, q, dq):
        pin = self.pin

        def one(qi, vi):
            return pin.computeKineticEnergy(self.model, self.data, qi, vi) + \
                pin.computePotentialEnergy(self.model, self.data, qi)
        return _each(one, q, dq, shape=())

    def forward_dynamics(self, q, dq, u):
        """ddq by the articulated-body algorithm (aba)."""
        return _each(lambda qi, vi, ui: self.pin.aba(self.model, self.data, qi, vi, ui), q, dq, u, shape=(self.n,))

    def xdot_jacobians(self, x, u):
        """(xdot, d xdot/dx, d xdot/du) with Pinocchio's analytic ABA derivatives, batched:

            d xdot/dx = [[0, I], [d ddq/dq, d ddq/d dq]],   d xdot/du = [[0], [M^-1]]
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

    # ----- task outputs ---------------------------------------------------------------------------
    def _kinematics(self, q, dq=None):
        """Placements, joint Jacobians and (with dq) the frame accelerations at ddq = 0."""
        pin = self.pin
        if dq is None:
            pin.forwardKinematics(self.model, self.data, q)
        else:
            pin.forwardKinematics(self.model, self.data, q, dq, np.zeros(self.n))
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def frame_position(self, frame: str, axes: str = "xyz") -> Output:
        """y = the world position of ``frame`` (the components in ``axes``), J = its linear Jacobian
        (LOCAL_WORLD_ALIGNED), Jdot dq = its classical acceleration at ddq = 0, and the matrix Jdot
        from Pinocchio's Jacobian time variation (its LOCAL_WORLD_ALIGNED linear rows are d/dt of J)."""
        fid, rows = self.frame_id(frame), _axes(axes)
        pin, LWA = self.pin, self.pin.LOCAL_WORLD_ALIGNED

        def h(q):
            def one(qi):
                pin.framesForwardKinematics(self.model, self.data, qi)      # placements only
                return self.data.oMf[fid].translation[rows]
            return _each(one, q, shape=(len(rows),))

        def J(q):
            def one(qi):
                self._kinematics(qi)
                return pin.getFrameJacobian(self.model, self.data, fid, LWA)[rows]
            return _each(one, q, shape=(len(rows), self.n))

        def jdq(q, dq):
            def one(qi, vi):
                self._kinematics(qi, vi)
                return pin.getFrameClassicalAcceleration(self.model, self.data, fid, LWA).linear[rows]
            return _each(one, q, dq, shape=(len(rows),))

        def jdot(q, dq):
            def one(qi, vi):
                pin.computeJointJacobiansTimeVariation(self.model, self.data, qi, vi)
                pin.updateFramePlacements(self.model, self.data)
                return pin.getFrameJacobianTimeVariation(self.model, self.data, fid, LWA)[rows]
            return _each(one, q, dq, shape=(len(rows), self.n))
        return Output(h, len(rows), jacobian=J, jdot_dq=jdq, complex_step=False, name=f"{frame}.position",
                      jdot=jdot)

    def frame_orientation(self, frame: str, target) -> Output:
        """y = log3(R_d^T R(q)) (SO(3) logarithm of the orientation error, a rotation vector in the
        frame's own axes; zero at the target R_d, set-point 0), J = Jlog3(R_e) J_local,angular, and
        Jdot dq = Jlog3(R_e) alpha_local + (d/dt Jlog3(R_e)) omega_local at ddq = 0.

        The error is smooth for rotations below pi; the CLF acts on this 3-D error.
        """
        fid, pin = self.frame_id(frame), self.pin
        Rd = _rotation("target", target)

        def h(q):
            def one(qi):
                pin.framesForwardKinematics(self.model, self.data, qi)      # placements only
                return pin.log3(Rd.T @ self.data.oMf[fid].rotation)
            return _each(one, q, shape=(3,))

        def J(q):
            def one(qi):
                self._kinematics(qi)
                Re = Rd.T @ self.data.oMf[fid].rotation
                return pin.Jlog3(Re) @ pin.getFrameJacobian(self.model, self.data, fid, pin.LOCAL)[3:]
            return _each(one, q, shape=(3, self.n))

        def jdq(q, dq):
            def one(qi, vi):
                self._kinematics(qi, vi)
                Re = Rd.T @ self.data.oMf[fid].rotation
                w = pin.getFrameVelocity(self.model, self.data, fid, pin.LOCAL).angular
                alpha = pin.getFrameAcceleration(self.model, self.data, fid, pin.LOCAL).angular
                s = JLOG_STEP / max(1.0, float(np.linalg.norm(w)))
                # d/dt Jlog3(R_e) along R_e' = R_e [w]x, by a central difference (Jlog3 is smooth)
                dJlog = (pin.Jlog3(Re @ pin.exp3(s * w)) - pin.Jlog3(Re @ pin.exp3(-s * w))) / (2 * s)
                return pin.Jlog3(Re) @ alpha + dJlog @ w
            return _each(one, q, dq, shape=(3,))
        return Output(h, 3, jacobian=J, jdot_dq=jdq, complex_step=False, name=f"{frame}.orientation")

    def centre_of_mass(self, axes: str = "xyz") -> Output:
        """y = the centre of mass (components ``axes``), J = jacobianCenterOfMass, Jdot dq = its
        acceleration at ddq = 0."""
        rows, pin = _axes(axes), self.pin

        def h(q):
            return _each(lambda qi: pin.centerOfMass(self.model, self.data, qi)[rows], q, shape=(len(rows),))

        def J(q):
            return _each(lambda qi: pin.jacobianCenterOfMass(self.model, self.data, qi)[rows], q,
                         shape=(len(rows), self.n))

        def jdq(q, dq):
            def one(qi, vi):
                pin.centerOfMass(self.model, self.data, qi, vi, np.zeros(self.n))
                return self.data.acom[0][rows]
            return _each(one, q, dq, shape=(len(rows),))
        return Output(h, len(rows), jacobian=J, jdot_dq=jdq, complex_step=False, name="com")

    def posture(self, joints=None) -> Output:
        """y = the positions of ``joints`` (names; all by default): J is a constant selection."""
        names = list(self.coordinate_names) if joints is None else list(joints)
        for j in names:
            if j not in self.coordinate_names:
                raise SpecError("posture.joints", f"unknown joint {j!r}; joints: {', '.join(self.coordinate_names)}")
        idx = [self.coordinate_names.index(j) for j in names]
        S = np.eye(self.n)[idx]
        return Output(lambda q: np.asarray(q)[..., idx], len(idx),
                      jacobian=lambda q: np.broadcast_to(S, np.shape(q)[:-1] + S.shape).copy(),
                      jdot_dq=lambda q, dq: np.zeros(np.shape(q)[:-1] + (len(idx),)), name="posture",
                      jdot=lambda q, dq: np.zeros(np.shape(q)[:-1] + S.shape))


def _axes(axes: str) -> list[int]:
    if not axes or any(a not in "xyz" for a in axes) or len(set(axes)) != len(axes):
        raise SpecError("axes", f"must be distinct letters of 'xyz', got {axes!r}")
    return ["xyz".index(a) for a in axes]


def _rotation(field: str, R) -> np.ndarray:
    R = np.asarray(R, float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise SpecError(field, f"expected a finite 3 x 3 rotation matrix, got shape {R.shape}")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-9 or np.linalg.det(R) < 0:
        raise SpecError(field, "is not a rotation (R^T R = I, det R = +1 within 1e-9)")
    return R
