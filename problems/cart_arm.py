"""The paper's case study (Section V): a two-link arm on a cart, q = (p, theta1, theta2).

Angles are measured from the upward vertical (the arm points up). With a = m1 l1 + m2 L1,
b = m2 l2, c = m2 L1 l2:

    M(q) = [[m0+m1+m2,      a cos th1,               b cos th2          ],
            [a cos th1,     m1 l1^2 + m2 L1^2 + I1,  c cos(th1 - th2)   ],
            [b cos th2,     c cos(th1 - th2),        m2 l2^2 + I2       ]]

    C(q, dq) = [[0, -a sin th1 dth1,            -b sin th2 dth2         ],
                [0,  0,                          c sin(th1 - th2) dth2   ],    <- paper: dth1 (wrong)
                [0, -c sin(th1 - th2) dth1,      0                       ]]

    G(q) = [0, -a g sin th1, -b g sin th2]

C follows from M by Christoffel symbols; the paper's entry (2,3) has dth1 where dth2 belongs (with it,
energy is not conserved and Mdot - 2C is not skew-symmetric; see the tests). Tasks (54)-(56):
y1 = p (cart), y2 = end-effector (x, y) (ee), y3 = theta1.

Every function below is written once, in numpy: the same code runs on CasADi symbols for the
compiled model numerics and the IPOPT reference (lexmpc/model/symbolic_arrays.py).
"""

from __future__ import annotations

import math

import numpy as np

from lexmpc import Coordinate, Hierarchy, Output, Problem, ProblemPlugin, Scenario, SpecError, Steps, System, Task
from lexmpc.problem.parameters import BOUNDED, PHYSICAL, Rule, smoothing_defaults
from lexmpc.validation import number, positive

# Set-point steps relative to y(x(0)) (docs/paper-errata.md): t, dp, dx_ee, dy_ee, dtheta1
PAPER_STEPS = [
    [0.0, 0.5, 0.3, -0.3, 0.0],
    [10.0, -0.5, -0.3, -0.5, 0.2],
    [20.0, 1.0, 0.5, -0.2, -0.3],
    [30.0, 0.0, 0.0, 0.0, 0.0],
    [40.0, 0.3, 0.2, -0.4, 0.1],
]


class CartArm(System):
    """Cart (force u0) with a two-link arm (torques u1, u2); every parameter in SI units."""

    name = "cart-arm"
    coordinate_names = ("p", "theta1", "theta2")
    input_names = ("force", "tau1", "tau2")

    def __init__(self, m0=2.0, m1=1.0, m2=1.0, L1=1.0, L2=1.0, l1=None, l2=None, I1=None, I2=None,
                 g=9.81, hc=0.0, u_max=None):
        self.m0, self.m1, self.m2 = (positive(k, v) for k, v in (("m0", m0), ("m1", m1), ("m2", m2)))
        self.L1, self.L2 = positive("L1", L1), positive("L2", L2)
        self.l1 = self.L1 / 2 if l1 is None else positive("l1", l1)
        self.l2 = self.L2 / 2 if l2 is None else positive("l2", l2)
        self.I1 = self.m1 * self.L1**2 / 12 if I1 is None else positive("I1", I1, allow_zero=True)
        self.I2 = self.m2 * self.L2**2 / 12 if I2 is None else positive("I2", I2, allow_zero=True)
        self.g, self.hc = number("g", g), number("hc", hc)
        self.a = self.m1 * self.l1 + self.m2 * self.L1
        self.b = self.m2 * self.l2
        self.c = self.m2 * self.L1 * self.l2
        self.M11 = self.m0 + self.m1 + self.m2
        self.M22 = self.m1 * self.l1**2 + self.m2 * self.L1**2 + self.I1
        self.M33 = self.m2 * self.l2**2 + self.I2
        self.set_input_bounds(u_max)
        # the closed-form forward dynamics hold for this class's own M and bias only
        self._own_model = type(self).bias is CartArm.bias and type(self).mass_matrix is CartArm.mass_matrix

    @property
    def has_float_dynamics(self) -> bool:
        """The closed-form float path, unless a subclass changes M or the bias."""
        return self._own_model

    def mass_matrix(self, q):
        q = np.asarray(q)
        th1, th2 = q[..., 1], q[..., 2]
        M = np.zeros(q.shape[:-1] + (3, 3), dtype=np.result_type(q, float))
        M[..., 0, 0], M[..., 1, 1], M[..., 2, 2] = self.M11, self.M22, self.M33
        M[..., 0, 1] = M[..., 1, 0] = self.a * np.cos(th1)
        M[..., 0, 2] = M[..., 2, 0] = self.b * np.cos(th2)
        M[..., 1, 2] = M[..., 2, 1] = self.c * np.cos(th1 - th2)
        return M

    def coriolis_matrix(self, q, dq):
        q, dq = np.asarray(q), np.asarray(dq)
        th1, th2, w1, w2 = q[..., 1], q[..., 2], dq[..., 1], dq[..., 2]
        s12 = np.sin(th1 - th2)
        C = np.zeros(q.shape[:-1] + (3, 3), dtype=np.result_type(q, dq, float))
        C[..., 0, 1] = -self.a * np.sin(th1) * w1
        C[..., 0, 2] = -self.b * np.sin(th2) * w2
        C[..., 1, 2] = self.c * s12 * w2
        C[..., 2, 1] = -self.c * s12 * w1
        return C

    def gravity(self, q):
        q = np.asarray(q)
        G = np.zeros(q.shape, dtype=np.result_type(q, float))
        G[..., 1] = -self.a * self.g * np.sin(q[..., 1])
        G[..., 2] = -self.b * self.g * np.sin(q[..., 2])
        return G

    def bias(self, q, dq):
        """C dq + G, written out (no matrix product)."""
        q, dq = np.asarray(q), np.asarray(dq)
        th1, th2, w1, w2 = q[..., 1], q[..., 2], dq[..., 1], dq[..., 2]
        s12 = np.sin(th1 - th2)
        out = self.gravity(q).astype(np.result_type(q, dq, float))
        out[..., 0] += -self.a * np.sin(th1) * w1**2 - self.b * np.sin(th2) * w2**2
        out[..., 1] += self.c * s12 * w2**2
        out[..., 2] += -self.c * s12 * w1**2
        return out

    def forward_dynamics(self, q, dq, u):
        """Ddq = M^-1 (u - C dq - G) by cofactors of the symmetric 3 x 3 M, for real states: plain
        floats for one state, vectorized for a batch (the MPC's rollouts call this thousands of times
        a step, and numpy's generic solve costs more than the arithmetic). Complex input (complex step)
        and subclasses with their own M or bias take the generic path.
        """
        q, dq, u = np.asarray(q), np.asarray(dq), np.asarray(u)
        if not self._own_model:
            return super().forward_dynamics(q, dq, u)
        real = q.dtype.kind == "f" and dq.dtype.kind == "f" and u.dtype.kind == "f"
        if q.ndim == 1 and real:
            return np.array(self.forward_dynamics_floats(q.tolist(), dq.tolist(), u.tolist()))
        # batched, or complex (the cofactor formulas are analytic, so complex steps go through them)
        q, dq, u = np.broadcast_arrays(q, dq, u)
        out, det = self._cofactor_solve(q[..., 1], q[..., 2], dq[..., 1], dq[..., 2],
                                        u[..., 0], u[..., 1], u[..., 2], np.sin, np.cos)
        return np.stack(out, axis=-1) / np.asarray(det)[..., None]

    def _cofactor_solve(self, t1, t2, w1, w2, u0, u1, u2, sin, cos):
        """(numerators of ddq, det M) of M ddq = u - C dq - G, with M's cofactors."""
        s1, c1, s2, c2 = sin(t1), cos(t1), sin(t2), cos(t2)
        s12, c12 = sin(t1 - t2), cos(t1 - t2)
        a, b, c, g = self.a, self.b, self.c, self.g
        r0 = u0 + a * s1 * w1 * w1 + b * s2 * w2 * w2                 # u - C dq - G, written out
        r1 = u1 + a * g * s1 - c * s12 * w2 * w2
        r2 = u2 + b * g * s2 + c * s12 * w1 * w1
        m00, m11, m22 = self.M11, self.M22, self.M33
        m01, m02, m12 = a * c1, b * c2, c * c12
        k00 = m11 * m22 - m12 * m12
        k01 = m02 * m12 - m01 * m22
        k02 = m01 * m12 - m02 * m11
        k11 = m00 * m22 - m02 * m02
        k12 = m01 * m02 - m00 * m12
        k22 = m00 * m11 - m01 * m01
        det = m00 * k00 + m01 * k01 + m02 * k02
        return (k00 * r0 + k01 * r1 + k02 * r2, k01 * r0 + k11 * r1 + k12 * r2,
                k02 * r0 + k12 * r1 + k22 * r2), det

    def forward_dynamics_floats(self, q, dq, u):
        """Ddq for one state as Python floats (used by lexmpc.model.rk4_zoh)."""
        out, det = self._cofactor_solve(q[1], q[2], dq[1], dq[2], u[0], u[1], u[2], math.sin, math.cos)
        return out[0] / det, out[1] / det, out[2] / det

    def energy(self, q, dq):
        """Kinetic 1/2 dq^T M dq plus potential m1 g y1 + m2 g y2 (heights of the link centres)."""
        kin = 0.5 * np.einsum("...i,...ij,...j->...", dq, self.mass_matrix(q), dq)
        th1, th2 = q[..., 1], q[..., 2]
        pot = self.g * (self.m1 * (self.hc + self.l1 * np.cos(th1))
                        + self.m2 * (self.hc + self.L1 * np.cos(th1) + self.l2 * np.cos(th2)))
        return kin + pot

    skeleton_base = "cart"

    def skeleton(self, q):
        """Cart (p, hc), elbow, end effector: the points (55) is made of, shape (..., 3, 2)."""
        q = np.asarray(q, float)
        p, t1, t2 = q[..., 0], q[..., 1], q[..., 2]
        x1, y1 = p + self.L1 * np.sin(t1), self.hc + self.L1 * np.cos(t1)
        x2, y2 = x1 + self.L2 * np.sin(t2), y1 + self.L2 * np.cos(t2)
        return np.stack([np.stack([p, np.full_like(p, self.hc)], -1), np.stack([x1, y1], -1),
                         np.stack([x2, y2], -1)], -2)

    # ----- task outputs (54)-(56), batched, with closed-form J and Jdot dq ------------------------
    def cart_position(self) -> Output:
        """y1 = p (54)."""
        return Coordinate(self, 0, name="cart")

    def end_effector(self) -> Output:
        """y2 = (p + L1 sin th1 + L2 sin th2, hc + L1 cos th1 + L2 cos th2) (55)."""
        L1, L2, hc = self.L1, self.L2, self.hc

        def h(q):
            q = np.asarray(q)
            p, t1, t2 = q[..., 0], q[..., 1], q[..., 2]
            return np.stack([p + L1 * np.sin(t1) + L2 * np.sin(t2), hc + L1 * np.cos(t1) + L2 * np.cos(t2)], -1)

        def J(q):
            q = np.asarray(q)
            t1, t2 = q[..., 1], q[..., 2]
            out = np.zeros(q.shape[:-1] + (2, 3), dtype=np.result_type(q, float))
            out[..., 0, 0] = 1.0
            out[..., 0, 1], out[..., 0, 2] = L1 * np.cos(t1), L2 * np.cos(t2)
            out[..., 1, 1], out[..., 1, 2] = -L1 * np.sin(t1), -L2 * np.sin(t2)
            return out

        def jdq(q, dq):
            q, dq = np.asarray(q), np.asarray(dq)
            t1, t2, w1, w2 = q[..., 1], q[..., 2], dq[..., 1], dq[..., 2]
            return np.stack([-L1 * np.sin(t1) * w1**2 - L2 * np.sin(t2) * w2**2,
                             -L1 * np.cos(t1) * w1**2 - L2 * np.cos(t2) * w2**2], -1)

        return Output(h, 2, jacobian=J, jdot_dq=jdq, name="ee")

    def joint(self, k: int) -> Output:
        """Y = q_k (y3 = theta1 (56) for k = 1)."""
        return Coordinate(self, k)


DEFAULTS = {
    # physical parameters (docs/paper-errata.md); None = derived: l_i = L_i / 2, I_i = m_i L_i^2 / 12
    "m0": 2.0, "m1": 1.0, "m2": 1.0, "L1": 1.0, "L2": 1.0,
    "l1": None, "l2": None, "I1": None, "I2": None, "g": 9.81, "hc": 0.0,
    "u_max": [np.inf, np.inf, np.inf],
    # joint limits: barrier rows above every task (pointwise, MPC), a safety filter (PD, nominal); inf: none
    "q_min": [-np.inf] * 3, "q_max": [np.inf] * 3, "dq_max": [np.inf] * 3,
    # scenario (64) and set-point table: rows [t, dp, dx_ee, dy_ee, dtheta1] relative to y(x(0))
    "q0": [0.0, np.pi / 6, np.pi / 3], "dq0": [0.0, 0.0, 0.0],
    "setpoints": PAPER_STEPS, "duration": 50.0, "dt": 0.02, "substeps": 10,
    # CLFs (59) and cost weights (62)
    "eps.cart": 3.0, "eps.ee": 4.0, "eps.theta1": 4.0,
    "weight.cart": 50.0, "weight.ee": 50.0, "weight.theta1": 50.0,
    "nu.cart": 1e3, "nu.ee": 1e3, "nu.theta1": 1e3,
    # controller gains: PD (65), input weight phi (62)
    "kp": 1.0, "kd": 5.0, "phi": 0.1,
}
#: input rates of the MPC and the pointwise CLF-QP, the latter's u_ref (docs/mpc.md, section 7): over
#: 50 s rate_weight = 0.01 cuts the MPC's total variation of u 19x at a J 3% below PD's; u_ref = G(q)
#: gives the pointwise CLF-QP a J of 1563 where the paper's u_ref = 0 (no rate term) gives 12049
SMOOTHING, SMOOTHING_DOCS = smoothing_defaults(rate_weight=0.01, pointwise_reference="gravity")
DEFAULTS.update(SMOOTHING)

DOCS = {
    "m0": "cart mass [kg]", "m1": "link 1 mass [kg]", "m2": "link 2 mass [kg]",
    "L1": "link 1 length [m]", "L2": "link 2 length [m]", "l1": "link 1 centre of mass [m] (L1/2)",
    "l2": "link 2 centre of mass [m] (L2/2)", "I1": "link 1 inertia [kg m^2] (m1 L1^2/12)",
    "I2": "link 2 inertia [kg m^2] (m2 L2^2/12)", "g": "gravity [m/s^2]", "hc": "cart height [m]",
    "u_max": "input bounds |u_j| <= u_max_j [N, N m]",
    "q_min": "lower joint limits (barrier rows: pointwise, MPC; safety filter: PD, nominal)",
    "q_max": "upper joint limits",
    "dq_max": "joint velocity limits |dq_j| <= dq_max_j", "q0": "initial q [m, rad, rad]",
    "dq0": "initial dq", "setpoints": "rows [t, dp, dx_ee, dy_ee, dtheta1], relative to y(x(0))",
    "duration": "run length [s]", "dt": "control period [s]", "substeps": "RK4 plant steps per period",
    "kp": "PD stiffness (65)", "kd": "PD damping (65)", "phi": "input weight of the cost (62)",
    **{f"eps.{t}": f"RES-CLF rate of task {t} (43)-(46)" for t in ("cart", "ee", "theta1")},
    **{f"weight.{t}": f"cost weight lambda of task {t} (62)" for t in ("cart", "ee", "theta1")},
    **{f"nu.{t}": f"slack weight nu of task {t} (14)-(18)" for t in ("cart", "ee", "theta1")},
    **SMOOTHING_DOCS,
}


def build(params) -> Problem:
    v = params.values
    arm = CartArm(**{k: v[k] for k in ("m0", "m1", "m2", "L1", "L2", "l1", "l2", "I1", "I2", "g", "hc", "u_max")})
    for key in ("l1", "l2", "I1", "I2"):          # the derived values, recorded as numbers
        params.derive(key, getattr(arm, key))
    outputs = {"cart": arm.cart_position(), "ee": arm.end_effector(), "theta1": arm.joint(1)}
    tasks = {name: Task(name, out, clf_epsilon=v[f"eps.{name}"], cost_weight=v[f"weight.{name}"],
                        slack_weight=v[f"nu.{name}"])
             for name, out in outputs.items()}
    hierarchy = Hierarchy([[tasks["cart"]], [tasks["ee"]], [tasks["theta1"]]])
    table = np.asarray(v["setpoints"], dtype=float)
    if table.ndim != 2 or table.shape[1] != 5:
        raise SpecError("setpoints", "expected rows [t, dp, dx_ee, dy_ee, dtheta1]")
    q0 = np.asarray(v["q0"], float)
    y0 = {name: out.value(q0) for name, out in outputs.items()}
    times = table[:, 0]
    setpoints = {"cart": Steps(times, y0["cart"] + table[:, 1:2], "setpoints"),
                 "ee": Steps(times, y0["ee"] + table[:, 2:4], "setpoints"),
                 "theta1": Steps(times, y0["theta1"] + table[:, 4:5], "setpoints")}
    scenario = Scenario(q0=q0, dq0=np.asarray(v["dq0"], float), setpoints=setpoints,
                        duration=v["duration"], dt=v["dt"], substeps=v["substeps"])
    labels = {"tasks": {"cart": ["p [m]"], "ee": ["x_ee [m]", "y_ee [m]"], "theta1": ["theta1 [rad]"]},
              "titles": {"cart": "Cart position (task 1)", "ee": "End-effector position (task 2)",
                         "theta1": "Angle of the first joint (task 3)"},
              "inputs": ["u0: force [N]", "u1: tau1 [N m]", "u2: tau2 [N m]"]}
    return Problem("cart-arm", arm, hierarchy, scenario, params, labels)


#: what the physical parameters accept besides their shapes (the shared keys have standard rules)
RULES = {**{k: PHYSICAL for k in ("m0", "m1", "m2", "L1", "L2", "l1", "l2")},
         "I1": Rule(minimum=0.0, maximum=1e12), "I2": Rule(minimum=0.0, maximum=1e12), "g": BOUNDED, "hc": BOUNDED}

PLUGIN = ProblemPlugin(
    name="cart-arm",
    summary="the paper's case study: a two-link arm on a cart, cart > end-effector > theta1",
    defaults=DEFAULTS, build=build, docs=DOCS, rules=RULES)
