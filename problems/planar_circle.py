"""Circle tracking: the end effector of a planar n-link arm follows a moving reference, posture below.

The reference is a :class:`lexmpc.setpoints.Trajectory` with exact derivatives (w = 2 pi / period,
phi = w t + phase):

    y_d(t)   = c + r (cos phi, sin phi)
    dy_d(t)  = r w (-sin phi, cos phi)
    ddy_d(t) = -r w^2 (cos phi, sin phi)

used as feed-forward by the nominal and PD laws (a_i = mu_i + ddy_d (51)), in eta = (y - y_d,
J dq - dy_d) by every controller, and along the horizon t_k = t + k h by the MPC
(lexmpc/controllers/mpc/horizon.py).

Hierarchy: end effector (2 dimensions) above posture (the n link angles). With n = 3 the posture gets
the one degree of freedom the end effector leaves (the self-motion) and keeps the elbow bent on one
side. The geometry is chosen well inside the workspace (centre at about half the reach, radius small
against it): the end-effector Jacobian stays far from singular along the circle. The run starts on
the circle with the circle's velocity: q0 is the configuration on y_d(0) nearest the posture set-point
(Gauss-Newton with the null-space step towards it), dq0 = J^+ dy_d(0).

The arm moves in a horizontal plane by default (g = 0, like a SCARA arm); ``g=9.81`` puts it in the
vertical plane (docs/examples.md: the pointwise CLF-QP then loses the circle).
"""

from __future__ import annotations

import numpy as np

from lexmpc import Constant, Hierarchy, Problem, ProblemPlugin, Scenario, SpecError, Task, Trajectory
from lexmpc.problem.parameters import BOUNDED, PHYSICAL, POSITIVE, Rule, smoothing_defaults
from lexmpc.validation import finite_vector, positive

from .planar_arm import sized
from .planar_chain import PlanarChain

POSTURE = [-0.2, 0.8, 1.9]         # elbow bent to one side; the end effector at (1.46, 1.35) m


def circle(centre, radius: float, period: float, phase: float = 0.0) -> Trajectory:
    """y_d(t) = c + r (cos(w t + phase), sin(w t + phase)), w = 2 pi / period, with exact dy_d, ddy_d."""
    c = finite_vector("centre", centre, 2)
    r, w = positive("radius", radius), 2.0 * np.pi / positive("period", period)

    def unit(t):
        a = w * t + phase
        return np.array([np.cos(a), np.sin(a)])

    def tangent(t):
        a = w * t + phase
        return np.array([-np.sin(a), np.cos(a)])

    return Trajectory(lambda t: c + r * unit(t), 2, dfn=lambda t: r * w * tangent(t),
                      ddfn=lambda t: -r * w * w * unit(t))


def start_on(output, y, dy, q_ref, iterations: int = 100, tol: float = 1e-10):
    """(q0, dq0): the configuration with h(q0) = y nearest q_ref, and dq0 = J^+ dy.

    Gauss-Newton on h(q) = y with a null-space step towards q_ref:
    q <- q + J^+ (y - h(q)) + 0.5 (I - J^+ J)(q_ref - q).
    """
    q = np.array(q_ref, dtype=float)
    for _ in range(iterations):
        J = output.jacobian(q)
        Jp = np.linalg.pinv(J)
        q = q + Jp @ (y - output.value(q)) + 0.5 * (np.eye(q.size) - Jp @ J) @ (q_ref - q)
    if np.linalg.norm(output.value(q) - y) > tol:
        raise SpecError("centre, radius", f"the start of the circle {np.round(y, 3).tolist()} is out of reach")
    return q, np.linalg.pinv(output.jacobian(q)) @ dy


def default_posture(n: int) -> list:
    """POSTURE for three links, else angles spread from -0.2 to 1.9 rad (bent to the same side)."""
    return list(POSTURE) if n == 3 else [-0.2 + 2.1 * k / max(n - 1, 1) for k in range(n)]


DEFAULTS = {"n": 3, "m": 1.0, "L": 1.0, "g": 0.0, "centre": [1.2, 1.2], "radius": 0.4, "period": 4.0,
            "phase": 0.0, "posture": list(POSTURE), "eps.ee": 0.5, "eps.posture": 0.5,
            "weight.ee": 5000.0, "weight.posture": 50.0, "duration": 8.0, "dt": 0.02, "substeps": 10, "kp": 1.0,
            "kd": 5.0, "phi": 0.1}
#: measured (docs/mpc.md, section 7): on this moving reference the rate term raises the MPC's J 2.6x
#: (w = 0.001) to 5x (w = 0.01) for at most a 2.2x smaller total variation, so none by default; with
#: g = 0, u_ref = G(q) is u_ref = 0, and the nominal law's input gives the pointwise CLF-QP its lowest J
SMOOTHING, SMOOTHING_DOCS = smoothing_defaults(rate_weight=0.0, pointwise_reference="nominal")
DEFAULTS.update(SMOOTHING)

DOCS = {"n": "number of links", "m": "mass of each link [kg]", "L": "length of each link [m]",
        "g": "gravity [m/s^2] (0: horizontal plane, 9.81: vertical plane)",
        "centre": "centre c of the circle [m]", "radius": "radius r of the circle [m]",
        "period": "time of one revolution [s]", "phase": "angle of the start on the circle [rad]",
        "posture": "set-point of the posture task (link angles from the upward vertical) [rad]",
        "eps.ee": "RES-CLF rate of the end-effector task (43)-(46)",
        "eps.posture": "RES-CLF rate of the posture task (43)-(46)",
        "weight.ee": "MPC cost weight lambda of the end-effector task (62)",
        "weight.posture": "MPC cost weight lambda of the posture task (62)",
        "duration": "run length [s]", "dt": "control period [s]", "substeps": "RK4 plant steps per period",
        "kp": "PD gain Kp (65)", "kd": "PD gain Kd (65)", "phi": "MPC cost weight phi (62)", **SMOOTHING_DOCS}


def build(params) -> Problem:
    v = params.values
    n = int(v["n"])
    arm = PlanarChain(n, m=v["m"], L=v["L"], g=v["g"])
    posture = sized(params, "posture", n, lambda: default_posture(n))
    ee = arm.point(n)
    ref = circle(v["centre"], v["radius"], v["period"], v["phase"])
    y0, dy0, _ = ref(0.0)
    q0, dq0 = start_on(ee, y0, dy0, posture)
    hierarchy = Hierarchy([[Task("ee", ee, clf_epsilon=v["eps.ee"], cost_weight=v["weight.ee"])],
                           [Task("posture", arm.posture(), clf_epsilon=v["eps.posture"],
                                 cost_weight=v["weight.posture"])]])
    scenario = Scenario(q0=q0, dq0=dq0, setpoints={"ee": ref, "posture": Constant(posture)},
                        duration=v["duration"], dt=v["dt"], substeps=v["substeps"])
    labels = {"tasks": {"ee": ["x_ee [m]", "y_ee [m]"], "posture": [f"theta{k + 1} [rad]" for k in range(n)]},
              "titles": {"ee": "End effector on the circle"}}
    return Problem("planar-circle", arm, hierarchy, scenario, params, labels)


PLUGIN = ProblemPlugin(name="planar-circle",
                       summary="a planar n-link arm whose end effector tracks a circle (moving reference) > posture",
                       defaults=DEFAULTS, build=build, docs=DOCS,
                       rules={"m": PHYSICAL, "L": PHYSICAL, "g": BOUNDED, "centre": BOUNDED, "radius": POSITIVE,
                              "period": POSITIVE, "phase": BOUNDED, "n": Rule(minimum=1, maximum=50, integer=True)})
