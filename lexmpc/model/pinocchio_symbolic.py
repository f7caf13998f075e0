"""A Pinocchio model's dynamics and frame kinematics on CasADi symbols, from the model's data.

pip's Pinocchio has no CasADi bindings, so the compiled model numerics of a robot from URDF are
built here from what the ``pinocchio.Model`` holds (joint types and axes, joint placements, parents,
inertias, armature, gravity): the recursive Newton-Euler algorithm in the joints' frames (Featherstone;
spatial motions and forces as (linear, angular), Pinocchio's order),

    v_i = X_i v_parent + S_i dq_i,   a_i = X_i a_parent + S_i ddq_i + v_i x S_i dq_i,   a_0 = (-g, 0)
    f_i = I_i a_i + v_i x* I_i v_i,  tau_i = S_i^T f_i,   f_parent += X_i^* f_i

so that bias = C dq + G = RNEA(q, dq, 0), M(q) = d RNEA(q, 0, ddq) / d ddq + diag(armature), and the
forward kinematics of frames (oMf = oMi * placement) with the SO(3) logarithm of an orientation
error. Joints: revolute about an axis (RX, RY, RZ, unaligned) and prismatic (PX, PY, PZ, unaligned);
anything else raises (the robot then keeps the numpy path). tests/test_pinocchio_symbolic.py checks
every quantity against Pinocchio on random states.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .symbolic_arrays import mechanical_xdot, require_casadi

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def joint_kind(joint: Any) -> tuple[str, np.ndarray]:
    """("revolute" | "prismatic", axis) of a one-degree-of-freedom Pinocchio joint model."""
    name = joint.shortname()
    for prefix, kind in (("JointModelR", "revolute"), ("JointModelP", "prismatic")):
        if name.startswith(prefix):
            rest = name[len(prefix):]
            if rest in _AXES:
                return kind, np.array(_AXES[rest])
            if rest in ("evoluteUnaligned", "rismaticUnaligned", "Unaligned"):
                return kind, np.asarray(joint.axis, float).ravel()
    raise ValueError(f"joint type {name} has no symbolic form here (revolute and prismatic joints only)")


def _skew(v: Any) -> Any:
    ca = require_casadi()
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]), ca.horzcat(v[2], 0, -v[0]), ca.horzcat(-v[1], v[0], 0))


def _rotation(axis: np.ndarray, angle: Any) -> Any:
    """Rodrigues: R = I + sin(a) [k] + (1 - cos(a)) [k]^2."""
    ca = require_casadi()
    K = ca.DM(np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]))
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * ca.mtimes(K, K)


class SymbolicRobot:
    """RNEA, M, bias and frame placements of a ``pinocchio.Model`` on CasADi symbols.

    Args:
        model: the Pinocchio model (one-degree-of-freedom joints).
    """

    def __init__(self, model: Any):
        self.model = model
        self.n = model.nv
        self.joints = [joint_kind(model.joints[i]) for i in range(1, model.njoints)]
        self.idx = [model.joints[i].idx_v for i in range(1, model.njoints)]

    def _local(self, i: int, qi: Any) -> tuple[Any, Any]:
        """(R, p) of parent <- joint i at coordinate qi: the joint placement times the joint motion."""
        ca = require_casadi()
        placement = self.model.jointPlacements[i]
        R0, p0 = ca.DM(placement.rotation), ca.DM(placement.translation)
        kind, axis = self.joints[i - 1]
        if kind == "revolute":
            return ca.mtimes(R0, _rotation(axis, qi)), p0
        return R0, p0 + ca.mtimes(R0, ca.DM(axis)) * qi

    def placements(self, q: Any) -> list[tuple[Any, Any]]:
        """(R, p) of every joint in the world (index 0: the universe)."""
        ca = require_casadi()
        out: list[tuple[Any, Any]] = [(ca.DM.eye(3), ca.DM.zeros(3))]
        for i in range(1, self.model.njoints):
            R, p = self._local(i, q[self.idx[i - 1]])
            Rp, pp = out[self.model.parents[i]]
            out.append((ca.mtimes(Rp, R), pp + ca.mtimes(Rp, p)))
        return out

    def rnea(self, q: Any, dq: Any, ddq: Any, gravity: bool = True) -> Any:
        """Tau = M(q) ddq + C(q, dq) dq + G(q) (without the armature), Featherstone's RNEA."""
        ca = require_casadi()
        m = self.model
        nj = m.njoints
        g = ca.DM(np.asarray(m.gravity.linear, float)) if gravity else ca.DM.zeros(3)
        v = [(ca.DM.zeros(3), ca.DM.zeros(3))] + [None] * (nj - 1)
        a = [(-g, ca.DM.zeros(3))] + [None] * (nj - 1)
        f: list[Any] = [None] * nj
        X: list[Any] = [None] * nj
        for i in range(1, nj):
            R, p = self._local(i, q[self.idx[i - 1]])
            X[i] = (R, p)
            kind, axis = self.joints[i - 1]
            k = self.idx[i - 1]
            S = (ca.DM(axis), ca.DM.zeros(3)) if kind == "prismatic" else (ca.DM.zeros(3), ca.DM(axis))
            vp, wp = v[m.parents[i]]
            ap, alp = a[m.parents[i]]
            # motion from the parent's frame into joint i's: w' = R^T w, v' = R^T (v + w x p)
            w_i = ca.mtimes(R.T, wp) + S[1] * dq[k]
            v_i = ca.mtimes(R.T, vp + ca.cross(wp, p)) + S[0] * dq[k]
            vJ = (S[0] * dq[k], S[1] * dq[k])
            al_i = ca.mtimes(R.T, alp) + S[1] * ddq[k] + ca.cross(w_i, vJ[1])
            a_i = ca.mtimes(R.T, ap + ca.cross(alp, p)) + S[0] * ddq[k] + ca.cross(v_i, vJ[1]) + ca.cross(w_i, vJ[0])
            v[i], a[i] = (v_i, w_i), (a_i, al_i)
            inertia = m.inertias[i]
            mass, c, Ic = float(inertia.mass), ca.DM(np.asarray(inertia.lever, float)), ca.DM(inertia.inertia)
            # spatial inertia at the joint's origin: h = m (v + w x c), L = Ic w + c x h
            h = mass * (v_i + ca.cross(w_i, c))
            dh = mass * (a_i + ca.cross(al_i, c))
            n_rate = ca.mtimes(Ic, al_i) + ca.cross(c, dh)
            L = ca.mtimes(Ic, w_i) + ca.cross(c, h)
            # f = I a + v x* (I v), with (v, w) x* (f, n) = (w x f, w x n + v x f)
            f[i] = (dh + ca.cross(w_i, h), n_rate + ca.cross(w_i, L) + ca.cross(v_i, h))
        tau: list[Any] = [None] * self.n
        for i in range(nj - 1, 0, -1):
            kind, axis = self.joints[i - 1]
            fi, ni = f[i]
            tau[self.idx[i - 1]] = ca.dot(ca.DM(axis), fi if kind == "prismatic" else ni)
            par = m.parents[i]
            if par > 0:
                R, p = X[i]
                fp, npar = ca.mtimes(R, fi), ca.mtimes(R, ni)
                f[par] = (f[par][0] + fp, f[par][1] + npar + ca.cross(p, fp))
        return ca.vertcat(*tau)

    def mass_matrix(self, q: Any) -> Any:
        """M(q) = d RNEA(q, 0, ddq) / d ddq + diag(armature)."""
        ca = require_casadi()
        ddq = ca.SX.sym("ddq_probe", self.n)
        tau = self.rnea(q, ca.DM.zeros(self.n), ddq, gravity=False)
        M = ca.substitute(ca.jacobian(tau, ddq), ddq, ca.DM.zeros(self.n))
        return M + ca.diag(ca.DM(np.asarray(self.model.armature, float)))

    def bias(self, q: Any, dq: Any) -> Any:
        """C(q, dq) dq + G(q) = RNEA(q, dq, 0)."""
        ca = require_casadi()
        return self.rnea(q, dq, ca.DM.zeros(self.n))

    def xdot(self, x: Any, u: Any) -> Any:
        """(dq, M^-1 (u - bias))."""
        q, dq = x[:self.n], x[self.n:]
        return mechanical_xdot(self.mass_matrix(q), self.bias(q, dq), dq, u)

    def frame(self, q: Any, frame_index: int) -> tuple[Any, Any]:
        """(R, p) of a frame in the world."""
        ca = require_casadi()
        fr = self.model.frames[frame_index]
        Rj, pj = self.placements(q)[fr.parentJoint]
        return ca.mtimes(Rj, ca.DM(fr.placement.rotation)), pj + ca.mtimes(Rj, ca.DM(fr.placement.translation))


def log3(R: Any) -> Any:
    """The SO(3) logarithm: theta / (2 sin theta) (R - R^T)^vee, theta = acos((tr R - 1) / 2); a
    Taylor branch near theta = 0 (1/2 + theta^2 / 12); not defined at theta = pi.
    """
    ca = require_casadi()
    c = ca.fmin(ca.fmax(0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0), -1.0), 1.0)
    theta = ca.acos(c)
    small = theta < 1e-4
    scale = ca.if_else(small, 0.5 + theta**2 / 12.0, theta / (2.0 * ca.sin(ca.if_else(small, 1.0, theta))))
    return scale * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
