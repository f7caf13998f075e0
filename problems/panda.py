"""The 7-DOF Franka Emika Panda from ``example-robot-data``, through Pinocchio (extra ``pin``).

Level 1: the position of the tool centre point ``panda_hand_tcp`` (3-D); level 2: its orientation
(SO(3) logarithm of the error, 3-D); level 3: the posture (7 joint angles). Seven joints for six
task coordinates leave one self-motion direction to the posture, which asks for the start posture
while the hand moves: the lowest level is met only in the null space of the two above.

The hand targets are the tool pose of a reachable configuration, q_goal = q0 + ``dq_goal``, so both
upper levels can be met exactly. The fingers are locked (open by ``finger`` each).

The URDF has no rotor inertia, so its wrist joints are very light (M's smallest eigenvalue is 0.0065
kg m^2 at the reference posture): a torque held for one 20 ms period then changes the wrist rates by
tens of rad/s, and the sampled pointwise CLF-QP, whose rows hold only at the sampling instants,
diverges. A real Panda has geared motors whose reflected inertia adds to the diagonal of M; the
plugin adds ``armature`` = 0.1 kg m^2 per joint (our default, of the order of geared joint drives;
set 0 for the bare URDF). Inputs are the
joint torques, bounded by the URDF's effort limits; the URDF's joint limits are the defaults of
``q_min``, ``q_max`` and ``dq_max`` (barrier rows where a controller takes them: set them to inf
to drop them). The URDF ships inside example-robot-data: nothing is downloaded.
"""

from __future__ import annotations

from importlib import metadata

import numpy as np

from lexmpc import (
    Constant,
    FrameOrientation,
    FramePosition,
    Hierarchy,
    MissingExtraError,
    PinocchioSystem,
    Posture,
    Problem,
    ProblemPlugin,
    Scenario,
    SpecError,
    Task,
)
from lexmpc.problem.parameters import Rule, smoothing_defaults

URDF_SUFFIX = "panda_description/urdf/panda.urdf"
TOOL = "panda_hand_tcp"
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")
#: example-robot-data's reference posture of the arm
Q_READY = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]


def panda_urdf() -> str:
    """Path of the Panda URDF installed by example-robot-data."""
    try:
        files = metadata.files("example-robot-data") or []
    except metadata.PackageNotFoundError:
        raise MissingExtraError("example-robot-data", "pin", "the panda problem") from None
    for f in files:
        if str(f).endswith(URDF_SUFFIX):
            return str(f.locate())
    raise MissingExtraError("example-robot-data", "pin", f"the panda problem (the installed one has no {URDF_SUFFIX})")


def panda_system(finger: float = 0.02, armature: float = 0.1, u_max=None) -> PinocchioSystem:
    """The arm with its fingers locked and ``armature`` (reflected rotor inertia [kg m^2], added to
    the diagonal of M) on every joint.
    """
    robot = PinocchioSystem.from_urdf(panda_urdf(), name="panda", locked={j: finger for j in FINGERS}, u_max=u_max)
    robot.set_armature(armature)
    return robot


DEFAULTS = {
    "q0": Q_READY, "dq0": [0.0] * 7,
    "dq_goal": [0.4, 0.3, -0.3, 0.4, 0.3, -0.3, 0.3],
    "finger": 0.02, "armature": 0.1, "duration": 5.0, "dt": 0.02, "substeps": 10,
    "eps.position": 1.0, "eps.orientation": 1.0, "eps.posture": 1.0,
    "weight.position": 50.0, "weight.orientation": 50.0, "weight.posture": 50.0,
    "nu.position": 1e3, "nu.orientation": 1e3, "nu.posture": 1e3,
    "kp": 16.0, "kd": 8.0, "phi": 0.1,
}
#: measured (docs/mpc.md, section 7): over 5 s rate_weight = 0.01 cuts the MPC's total variation 7x
#: for 2% more J (still 38% below PD's); u_ref = G(q): pointwise J 306 where u_ref = 0 gives 4555
SMOOTHING, SMOOTHING_DOCS = smoothing_defaults(rate_weight=0.01, pointwise_reference="gravity")
DEFAULTS.update(SMOOTHING)
DOCS = {
    "q0": "initial joint angles [rad] (example-robot-data's reference posture)", "dq0": "initial joint rates",
    "dq_goal": "the hand's target pose is that of q0 + dq_goal [rad] (reachable by construction)",
    "finger": "opening of each locked finger [m]",
    "armature": "reflected rotor inertia on every joint [kg m^2] (the URDF has none; 0: the bare URDF)",
    "duration": "run length [s]", "dt": "control period [s]",
    "substeps": "RK4 plant steps per period", "kp": "PD stiffness (65)", "kd": "PD damping (65)",
    "phi": "input weight of the cost (62)",
    "u_max": "torque bounds [N m] (the URDF's effort limits)",
    "q_min": "lower joint limits [rad] (the URDF's)", "q_max": "upper joint limits [rad] (the URDF's)",
    "dq_max": "joint velocity limits [rad/s] (the URDF's)",
    **{f"{k}.{t}": f"{what} of task {t}" for t in ("position", "orientation", "posture")
       for k, what in (("eps", "RES-CLF rate (43)-(46)"), ("weight", "cost weight lambda (62)"),
                       ("nu", "slack weight nu (14)-(18)"))},
    **SMOOTHING_DOCS,
}


def build(params) -> Problem:
    v = params.values
    robot = panda_system(v["finger"], v["armature"], u_max=v.get("u_max"))
    q0 = np.asarray(v["q0"], float)
    goal = q0 + np.asarray(v["dq_goal"], float)
    if goal.shape != (7,):
        raise SpecError("dq_goal", f"expected 7 entries, got {goal.size}")
    position = FramePosition(robot, TOOL)
    orientation = FrameOrientation(robot, TOOL, target=_tool_rotation(robot, goal))
    posture = Posture(robot)
    outs = {"position": position, "orientation": orientation, "posture": posture}
    tasks = {k: Task(k, o, clf_epsilon=v[f"eps.{k}"], cost_weight=v[f"weight.{k}"], slack_weight=v[f"nu.{k}"])
             for k, o in outs.items()}
    hierarchy = Hierarchy([[tasks["position"]], [tasks["orientation"]], [tasks["posture"]]])
    setpoints = {"position": Constant(position.value(goal)), "orientation": Constant(np.zeros(3)),
                 "posture": Constant(q0)}
    scenario = Scenario(q0=q0, dq0=np.asarray(v["dq0"], float), setpoints=setpoints, duration=v["duration"],
                        dt=v["dt"], substeps=v["substeps"])
    labels = {"tasks": {"position": ["x [m]", "y [m]", "z [m]"],
                        "orientation": ["log_x [rad]", "log_y [rad]", "log_z [rad]"],
                        "posture": [f"q{k + 1} [rad]" for k in range(7)]},
              "titles": {"position": "Hand position (level 1)", "orientation": "Hand orientation error (level 2)",
                         "posture": "Posture (level 3)"},
              "inputs": [f"tau{k + 1} [N m]" for k in range(7)]}
    # Every controller keeps its default QP: DAQP for the pointwise CLF-QP (5 s with u_ref = G(q): no
    # failure, 1.1 ms a step against 8.6 ms on CLARABEL; OSQP reaches its iteration limit on 149 of 250
    # steps on this robot), the condensed level QP with DAQP for the MPC (no fallback over 5 s in the
    # realtime and default modes, scripts/panda_controllers.py)
    return Problem("panda", robot, hierarchy, scenario, params, labels)


def _tool_rotation(robot: PinocchioSystem, q: np.ndarray) -> np.ndarray:
    robot.pin.framesForwardKinematics(robot.model, robot.data, q)
    return robot.data.oMf[robot.frame_id(TOOL)].rotation.copy()


def _defaults() -> dict:
    """The defaults, with the URDF's limits when the extra is installed (inf otherwise: the plugin
    is still listed, and building it says what to install).
    """
    out = dict(DEFAULTS)
    try:
        robot = panda_system()
    except MissingExtraError:
        lim = {"u_max": [np.inf] * 7, "q_min": [-np.inf] * 7, "q_max": [np.inf] * 7, "dq_max": [np.inf] * 7}
    else:
        q_min, q_max, dq_max = robot.joint_limits()
        lim = {"u_max": robot.u_max.tolist(), "q_min": q_min.tolist(), "q_max": q_max.tolist(),
               "dq_max": dq_max.tolist()}
    out.update(lim)
    return out


PLUGIN = ProblemPlugin(name="panda",
                       summary="7-DOF Franka Panda from URDF (Pinocchio): hand position > orientation > posture",
                       defaults=_defaults, build=build, docs=DOCS,
                       rules={"finger": Rule(minimum=0.0, maximum=0.04), "armature": Rule(minimum=0.0, maximum=1e12)})
