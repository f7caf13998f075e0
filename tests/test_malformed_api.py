"""Malformed Python API inputs: each is refused with a SpecError naming the field, before anything runs.

Every case is a call that must raise :class:`lexmpc.SpecError` (or its subclass UnknownNameError)
whose ``.field`` is one of the case's acceptable names (the same name, or NAME.part / NAME[k], or
one of a comma-separated list of fields). Any other exception (a raw TypeError, ValueError,
AttributeError, ...) is a bug, and so is an input that is accepted. No QP solver may be called
(``QPSolver.solve`` and ``cvxpy.Problem.solve`` are replaced by recorders that raise
AssertionError), and ``simulate`` is driven by a spy controller that counts its steps: a
simulation that starts has not refused its input.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

import lexmpc.qp.solver
from lexmpc import (
    Constant,
    Controller,
    Coordinate,
    Hierarchy,
    JointLimits,
    LexMPC,
    MinNormLaw,
    Output,
    PDLaw,
    PointwiseCLFQP,
    Posture,
    References,
    ResClf,
    SpecError,
    StepResult,
    Steps,
    Task,
    Trajectory,
    load_problem,
    simulate,
)
from lexmpc.problems.cart_arm import CartArm
from lexmpc.problems.planar_chain import PlanarChain

MIN_CORPUS = 100
NAN, INF = float("nan"), float("inf")

ARM = CartArm()
CART = Task("cart", ARM.cart_position(), clf_epsilon=3.0)
EE = Task("ee", ARM.end_effector(), clf_epsilon=4.0)
THETA1 = Task("theta1", Coordinate(ARM, "theta1"), clf_epsilon=4.0)
SPEC = Hierarchy([[CART], [EE], [THETA1]])
GOOD = {"cart": [0.5], "ee": [1.5, 1.0], "theta1": [0.5]}
REFS = References(SPEC, GOOD)
X0 = ARM.state(q=[0.0, np.pi / 6, np.pi / 3])


class Spy(Controller):
    """A controller that counts its steps (a simulation that calls it has started)."""

    name = "spy"
    steps = 0

    def step(self, t, x, references):
        Spy.steps += 1
        return StepResult(u=np.zeros(len(x) // 2))


def sim(system=ARM, controller=None, x0=X0, references=REFS, duration=0.1, **kw):
    """simulate() with the spy controller (a default short run)."""
    return simulate(system, Spy() if controller is None else controller, x0, references, duration, **kw)


def with_reference(schedule, task: str = "cart"):
    """simulate() of the case study with ``schedule`` as the set-point of ``task``."""
    return lambda: sim(references=References(SPEC, {**GOOD, task: schedule}))


def with_output(output: Output, dim: int = 1):
    """simulate() of a one-task hierarchy whose task 'bad' has ``output``."""
    def call():
        spec = Hierarchy([[Task("bad", output)]])
        return sim(references=References(spec, {"bad": np.zeros(dim)}))
    return call


_CONTROLLERS: dict[str, Controller] = {}


def controller(name: str) -> Controller:
    """One controller of each kind on the case study, built once (building solves nothing)."""
    if name not in _CONTROLLERS:
        build = {"pd": lambda: PDLaw(ARM, SPEC), "nominal": lambda: MinNormLaw(ARM, SPEC),
                 "pointwise": lambda: PointwiseCLFQP(ARM, SPEC), "mpc": lambda: LexMPC(ARM, SPEC)}[name]
        _CONTROLLERS[name] = build()
    return _CONTROLLERS[name]


# ----- the corpus ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    id: str
    call: Callable[[], object]
    fields: tuple[str, ...]


CASES: list[Case] = []


def case(id_: str, call: Callable[[], object], *fields: str) -> None:
    CASES.append(Case(id_, call, fields))


# Task
for name in ["", "a b", "a.b", "a,b", "a=b", 3, None, b"cart"]:
    case(f"Task(name={name!r})", lambda name=name: Task(name, ARM.cart_position()), "task.name")
for output in ["x", None, (lambda q: q), 5, ARM]:
    case(f"Task(output={output!r:.30})", lambda output=output: Task("t", output), "t.output")
for key in ("clf_epsilon", "cost_weight", "slack_weight"):
    for value in [0, -1, NAN, INF, -INF, "abc", None, 1j, [1.0, 2.0], True]:
        case(f"Task({key}={value!r})", lambda key=key, value=value: Task("t", ARM.cart_position(), **{key: value}),
             f"t.{key}")
for label, Q in [("3x3", np.eye(3)), ("zeros", np.zeros((2, 2))), ("non-symmetric", [[1.0, 2.0], [0.0, 1.0]]),
                 ("NaN", [[NAN, 0.0], [0.0, 1.0]]), ("negative", -np.eye(2)), ("text", "abc"), ("1x2", [[1.0, 0.0]]),
                 ("inf", np.diag([INF, INF])), ("indefinite", [[1.0, 0.0], [0.0, -1.0]])]:
    case(f"Task(clf_state_weight={label})", lambda Q=Q: Task("t", ARM.cart_position(), clf_state_weight=Q),
         "t.clf_state_weight")

# Hierarchy
for label, levels in [("empty", []), ("flat list", [CART, EE]), ("flat tuple", (CART,)),
                      ("duplicate levels", [[CART], [CART]]), ("duplicate in a level", [[CART, CART]]),
                      ("duplicate name", [[CART], [Task("cart", ARM.joint(2))]]), ("text item", [[CART, "ee"]]),
                      ("None item", [[CART], [None]]), ("empty level", [[]]), ("empty second level", [[CART], []]),
                      ("text", "abc"), ("None", None), ("number", 5), ("number level", [[CART], 5]),
                      ("dict", {"a": [CART]}), ("text level", [[CART], "ee"]),
                      ("output item", [[ARM.cart_position()]])]:
    case(f"Hierarchy({label})", lambda levels=levels: Hierarchy(levels), "hierarchy.levels")

# Output
for h in [5, "h", None]:
    case(f"Output(h={h!r})", lambda h=h: Output(h, 1), "output.h")
case("Output(h=5, name='y')", lambda: Output(5, 1, name="y"), "y.h")
for dim in [0, -1, 1.5, "2", True, None, NAN, INF, [1]]:
    case(f"Output(dim={dim!r})", lambda dim=dim: Output(lambda q: q[..., :1], dim), "output.dim")
for key, value in [("jacobian", 5), ("jdot_dq", "x"), ("jdot", 3), ("casadi_h", 1.0)]:
    case(f"Output({key}={value!r})", lambda key=key, value=value: Output(lambda q: q[..., :1], 1, **{key: value}),
         f"output.{key}")
case("Output(name=5)", lambda: Output(lambda q: q[..., :1], 1, name=5), "output.name")

# ResClf
for m in [0, -1, 1.5, True, None, "a"]:
    case(f"ResClf(m={m!r})", lambda m=m: ResClf(m, 1.0), "task.dim")
for eps in [0, -1, NAN, INF, None]:
    case(f"ResClf(eps={eps!r})", lambda eps=eps: ResClf(1, eps), "task.eps")
for label, Q in [("3x3", np.eye(3)), ("zeros", np.zeros((2, 2))), ("non-symmetric", [[1.0, 2.0], [0.0, 1.0]]),
                 ("NaN", [[NAN, 0.0], [0.0, 1.0]]), ("negative", -np.eye(2))]:
    case(f"ResClf(Q={label})", lambda Q=Q: ResClf(1, 1.0, Q), "task.Q")
case("ResClf(eps=0, field='cart')", lambda: ResClf(1, 0.0, field="cart"), "cart.eps")

# Constant
for label, value in [("NaN", [NAN]), ("inf", [INF]), ("-inf", [0.0, -INF]), ("2-D", [[1.0, 2.0]]), ("text", "abc"),
                     ("None entry", [None]), ("matrix", np.zeros((2, 2))), ("empty", [])]:
    case(f"Constant({label})", lambda value=value: Constant(value), "setpoint")
case("Constant(NaN, field='sp')", lambda: Constant([NAN], field="sp"), "sp")

# Steps
for label, times, values, field in [
        ("NaN value", [0, 1], [[1.0], [NAN]], "setpoint.values"),
        ("inf value", [0, 1], [[1.0], [INF]], "setpoint.values"),
        ("equal times", [0, 0], [[1.0], [2.0]], "setpoint.times"),
        ("decreasing times", [0, 2, 1], [[1.0], [2.0], [3.0]], "setpoint.times"),
        ("not from 0", [1, 2], [[1.0], [2.0]], "setpoint.times"),
        ("negative time", [-1, 0], [[1.0], [2.0]], "setpoint.times"),
        ("NaN time", [0, NAN], [[1.0], [2.0]], "setpoint.times"),
        ("inf time", [0, INF], [[1.0], [2.0]], "setpoint.times"),
        ("no times", [], [], "setpoint.times"),
        ("2-D times", [[0, 1]], [[1.0], [2.0]], "setpoint.times"),
        ("text times", "abc", [[1.0]], "setpoint.times"),
        ("too few rows", [0, 1], [[1.0]], "setpoint.values"),
        ("too many rows", [0, 1], [[1.0], [2.0], [3.0]], "setpoint.values"),
        ("ragged rows", [0, 1], [[1.0], [2.0, 3.0]], "setpoint.values"),
        ("text values", [0, 1], "ab", "setpoint.values"),
        ("3-D values", [0], [[[1.0]]], "setpoint.values"),
        ("None values", [0, 1], None, "setpoint.values")]:
    case(f"Steps({label})", lambda times=times, values=values: Steps(times, values), field)
case("Steps(equal times, field='sp')", lambda: Steps([0, 0], [[1.0], [2.0]], field="sp"), "sp.times")

# Trajectory, through References and simulate (refused at construction or before the run starts)
TRAJ = ("setpoints.cart", "setpoint", "trajectory", "fn", "dim", "dfn", "ddfn", "h")
for label, make in [
        ("NaN", lambda: Trajectory(lambda t: [NAN], 1)),
        ("inf from t = 0.04", lambda: Trajectory(lambda t: [INF if t > 0.03 else 0.0], 1)),
        ("NaN dfn", lambda: Trajectory(lambda t: [0.0], 1, dfn=lambda t: [NAN])),
        ("inf ddfn", lambda: Trajectory(lambda t: [0.0], 1, ddfn=lambda t: [INF])),
        ("h = 0", lambda: Trajectory(lambda t: [0.0], 1, h=0.0)),
        ("h = NaN", lambda: Trajectory(lambda t: [0.0], 1, h=NAN)),
        ("dim 2 for a task of 1", lambda: Trajectory(lambda t: [0.0, 0.0], 2)),
        ("dim 0", lambda: Trajectory(lambda t: [], 0)),
        ("fn of the wrong size", lambda: Trajectory(lambda t: [0.0, 0.0], 1)),
        ("dfn of the wrong size", lambda: Trajectory(lambda t: [0.0], 1, dfn=lambda t: [0.0, 0.0])),
        ("fn not callable", lambda: Trajectory(5, 1)),
        ("dim text", lambda: Trajectory(lambda t: [0.0], "x")),
        ("dim 1.5", lambda: Trajectory(lambda t: [0.0], 1.5)),
        ("fn raises from t = 0.06", lambda: Trajectory(lambda t: [math.sqrt(0.05 - t)], 1)),
        ("fn returns text", lambda: Trajectory(lambda t: ["a"], 1))]:
    def call(make=make):
        return with_reference(make())()
    case(f"Trajectory({label})", call, *TRAJ)

# References
for label, schedules, fields in [
        ("missing task", {"cart": [0.5], "ee": [1.5, 1.0]}, ("setpoints.theta1",)),
        ("unknown task", {**GOOD, "foo": [1.0]}, ("setpoints",)),
        ("wrong dimension", {**GOOD, "ee": [1.0]}, ("setpoints.ee",)),
        ("wrong dimension of a schedule", {**GOOD, "cart": Constant([0.5, 0.5])}, ("setpoints.cart",)),
        ("a list", [[0.5], [1.5, 1.0], [0.5]], ("setpoints",)),
        ("None", None, ("setpoints",)),
        ("text", "cart=0.5", ("setpoints",)),
        ("pairs", [("cart", [0.5]), ("ee", [1.5, 1.0]), ("theta1", [0.5])], ("setpoints",)),
        ("NaN set-point", {**GOOD, "cart": [NAN]}, ("setpoints.cart",)),
        ("inf set-point", {**GOOD, "ee": [1.0, INF]}, ("setpoints.ee",)),
        ("text set-point", {**GOOD, "cart": "abc"}, ("setpoints.cart",)),
        ("2-D set-point", {**GOOD, "cart": [[0.5]]}, ("setpoints.cart",)),
        ("None set-point", {**GOOD, "cart": None}, ("setpoints.cart",)),
        ("number key", {**GOOD, 1: [0.5]}, ("setpoints",))]:
    case(f"References({label})", lambda schedules=schedules: References(SPEC, schedules), *fields)
for label, hierarchy in [("text", "spec"), ("None", None), ("list of levels", [[CART], [EE], [THETA1]])]:
    case(f"References(hierarchy={label})", lambda hierarchy=hierarchy: References(hierarchy, GOOD), "hierarchy")

# Coordinate, Posture
for coordinate in [3, -1, 1.0, True, None, "foo", "P", [0]]:
    case(f"Coordinate({coordinate!r})", lambda coordinate=coordinate: Coordinate(ARM, coordinate), "coordinate")
for joints in [[0, 3], ["foo"], [], [True], [1.5], 5, [0, 0]]:
    case(f"Posture({joints!r})", lambda joints=joints: Posture(ARM, joints), "posture.joints")

# input bounds, physical parameters
for u_max in [0, -1, [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], NAN, [1.0, NAN, 1.0], [[1.0, 1.0, 1.0]], "abc", -INF,
              [INF, 0.0, 1.0], True, [True, 1.0, 1.0]]:
    case(f"CartArm(u_max={u_max!r})", lambda u_max=u_max: CartArm(u_max=u_max), "u_max")
for u_min in [1.0, 0.0, [-1.0, -1.0], NAN]:
    case(f"set_input_bounds(u_min={u_min!r})", lambda u_min=u_min: CartArm().set_input_bounds(1.0, u_min), "u_min")
for key, value in [("m0", 0), ("m0", NAN), ("m1", -1), ("L1", -1), ("L2", INF), ("l1", 0), ("I1", -1),
                   ("m0", True), ("g", NAN), ("hc", INF), ("g", "abc")]:
    def call(key=key, value=value):
        return sim(system=CartArm(**{key: value}))
    case(f"CartArm({key}={value!r})", call, key)

# PlanarChain
for n in [0, -1, 1.5, "3", None, NAN, INF, [3], True]:
    case(f"PlanarChain(n={n!r})", lambda n=n: PlanarChain(n), "n")
for key, value in [("m", [1.0, 2.0]), ("m", 0.0), ("m", NAN), ("L", -1.0), ("L", [1.0, 1.0, INF]), ("m0", 0.0),
                   ("u_max", 0.0)]:
    case(f"PlanarChain({key}={value!r})", lambda key=key, value=value: PlanarChain(3, cart=True, **{key: value}), key)
_CHAIN = PlanarChain(1)
case("PlanarChain(g=nan)", lambda: sim(system=PlanarChain(1, g=NAN), x0=np.zeros(2),
                                       references=References(Hierarchy([[Task("a", Coordinate(_CHAIN, 0))]]),
                                                             {"a": [0.0]})),
     "g")

# JointLimits
for label, kwargs, fields in [
        ("q_min = q_max", {"q_min": [0.0] * 3, "q_max": [0.0] * 3}, ("q_min", "q_max")),
        ("q_min > q_max", {"q_min": 1.0, "q_max": 0.0}, ("q_min", "q_max")),
        ("q_min = inf", {"q_min": INF}, ("q_min",)),
        ("q_max = -inf", {"q_max": -INF}, ("q_max",)),
        ("dq_max = 0", {"dq_max": 0.0}, ("dq_max",)),
        ("dq_max < 0", {"dq_max": -1.0}, ("dq_max",)),
        ("dq_max with a 0", {"dq_max": [1.0, 0.0, 1.0]}, ("dq_max",)),
        ("dq_max = -inf", {"dq_max": -INF}, ("dq_max",)),
        ("k0 < 0", {"k0": -1.0}, ("k0",)),
        ("k0 = 0", {"k0": 0.0}, ("k0",)),
        ("k1 = 0", {"k1": 0.0}, ("k1",)),
        ("kv < 0", {"kv": -1.0}, ("kv",)),
        ("margin < 0", {"margin": -1.0}, ("margin",)),
        ("margin NaN", {"margin": NAN}, ("margin",)),
        ("q_min NaN", {"q_min": [NAN, 0.0, 0.0]}, ("q_min",)),
        ("q_max NaN", {"q_max": [NAN, 1.0, 1.0]}, ("q_max",)),
        ("dq_max NaN", {"dq_max": NAN}, ("dq_max",)),
        ("q_min of 2", {"q_min": [0.0, 0.0]}, ("q_min",)),
        ("q_max text", {"q_max": "abc"}, ("q_max",)),
        ("dq_max of 4", {"dq_max": [1.0] * 4}, ("dq_max",))]:
    case(f"JointLimits({label})", lambda kwargs=kwargs: JointLimits(3, **kwargs), *fields)
for n in [-1, 1.5]:
    case(f"JointLimits(n={n!r})", lambda n=n: JointLimits(n, q_max=1.0), "n")

# controllers' options
for key, values in [("kp", [0, -1, NAN, INF, None, True]), ("kd", [0, -1, NAN, "abc"]),
                    ("damping_threshold", [0, -1, NAN])]:
    for value in values:
        case(f"PDLaw({key}={value!r})", lambda key=key, value=value: PDLaw(ARM, SPEC, **{key: value}), key)
case("MinNormLaw(damping_threshold=-1)", lambda: MinNormLaw(ARM, SPEC, damping_threshold=-1.0), "damping_threshold")
for label, make, field in [
        ("PDLaw(system='arm')", lambda: PDLaw("arm", SPEC), "system"),
        ("PDLaw(hierarchy=list)", lambda: PDLaw(ARM, [[CART], [EE], [THETA1]]).step(0.0, X0, REFS), "hierarchy"),
        ("PDLaw(barriers='x')", lambda: PDLaw(ARM, SPEC, barriers="x"), "barriers"),
        ("LexMPC(barriers='x')", lambda: LexMPC(ARM, SPEC, barriers="x"), "barriers"),
        ("PointwiseCLFQP(barriers=5)", lambda: PointwiseCLFQP(ARM, SPEC, barriers=5), "barriers")]:
    case(label, make, field)
for key, values in [("horizon", [0, -1, NAN, INF, None, "abc", True]), ("intervals", [0, -1, 2.5, NAN, True, None]),
                    ("input_weight", [0, -1, NAN, INF]), ("mode", ["foo", "", None, 5, "DEFAULT", ["default"]]),
                    ("solver", ["foo", 5, "GLPK", ""]), ("sqp_iterations", [0, -1, 1.5, True]),
                    ("deadline", [0, -1, NAN, -INF]), ("model_substeps", [0, 1.5, -1]), ("sqp_tol", [0, -1, NAN])]:
    for value in values:
        case(f"LexMPC({key}={value!r})", lambda key=key, value=value: LexMPC(ARM, SPEC, **{key: value}), key)
for value in ["foo", "", None, 5, "GLPK"]:
    case(f"PointwiseCLFQP(solver={value!r})", lambda value=value: PointwiseCLFQP(ARM, SPEC, solver=value), "solver")

# input rates and the pointwise reference
for make, name in [(LexMPC, "LexMPC"), (PointwiseCLFQP, "PointwiseCLFQP")]:
    for key, values in [("rate_weight", [-1, NAN, INF, -INF, "abc", True, [0.1, 0.1], [0.1] * 4, [[0.1] * 3],
                                         [0.1, NAN, 0.1], [True, 0.1, 0.1]]),
                        ("rate_max", [0, -1, NAN, -INF, "abc", True, [1.0, 1.0], [1.0, 0.0, 1.0], [[1.0] * 3]])]:
        for value in values:
            case(f"{name}({key}={value!r})", lambda make=make, key=key, value=value: make(ARM, SPEC, **{key: value}),
                 key)
for value in ["foo", "", None, 5, "Gravity", ["zero"]]:
    case(f"PointwiseCLFQP(reference={value!r})", lambda value=value: PointwiseCLFQP(ARM, SPEC, reference=value),
         "reference")
for label, t, u, field in [("NaN time", NAN, [0.0] * 3, "t"), ("short input", 0.0, [0.0] * 2, "u"),
                           ("NaN input", 0.0, [NAN, 0.0, 0.0], "u"), ("text input", 0.0, "abc", "u")]:
    case(f"LexMPC.set_previous_input({label})",
         lambda t=t, u=u: LexMPC(ARM, SPEC, rate_weight=0.01).set_previous_input(t, u), field)

# controller.step
for name in ("pd", "nominal", "pointwise", "mpc"):
    for label, t, x, refs, field in [("NaN state", 0.0, np.full(6, NAN), REFS, "x"),
                                     ("inf state", 0.0, np.r_[X0[:5], INF], REFS, "x"),
                                     ("short state", 0.0, X0[:5], REFS, "x"),
                                     ("NaN time", NAN, X0, REFS, "t"),
                                     ("dict references", 0.0, X0, GOOD, "references")]:
        case(f"{name}.step({label})", lambda name=name, t=t, x=x, refs=refs: controller(name).step(t, x, refs),
             field)
for label, t, x, field in [("long state", 0.0, np.r_[X0, 0.0], "x"), ("2-D state", 0.0, X0[None], "x"),
                           ("text state", 0.0, "abc", "x"), ("None state", 0.0, None, "x"),
                           ("-inf state", 0.0, np.r_[-INF, X0[1:]], "x"), ("inf time", INF, X0, "t"),
                           ("text time", "abc", X0, "t"), ("None time", None, X0, "t")]:
    case(f"pd.step({label})", lambda t=t, x=x: controller("pd").step(t, x, REFS), field)
case("pd(t, x, None)", lambda: controller("pd")(0.0, X0, None), "references")

# simulate
for label, kwargs, field in [
        ("NaN x0", {"x0": np.full(6, NAN)}, "x0"),
        ("short x0", {"x0": X0[:5]}, "x0"),
        ("None x0", {"x0": None}, "x0"),
        ("text x0", {"x0": "abc"}, "x0"),
        ("2-D x0", {"x0": X0[None]}, "x0"),
        ("duration 0", {"duration": 0.0}, "duration"),
        ("duration < 0", {"duration": -1.0}, "duration"),
        ("duration NaN", {"duration": NAN}, "duration"),
        ("duration inf", {"duration": INF}, "duration"),
        ("duration 0.001", {"duration": 0.001}, "duration"),
        ("duration 0.015 (dt 0.02)", {"duration": 0.015}, "duration"),
        ("duration None", {"duration": None}, "duration"),
        ("duration text", {"duration": "abc"}, "duration"),
        ("duration True", {"duration": True}, "duration"),
        ("dt 0", {"dt": 0.0}, "dt"),
        ("dt < 0", {"dt": -0.02}, "dt"),
        ("dt NaN", {"dt": NAN}, "dt"),
        ("dt inf", {"dt": INF}, "dt"),
        ("substeps 0", {"substeps": 0}, "substeps"),
        ("substeps 1.5", {"substeps": 1.5}, "substeps"),
        ("substeps -1", {"substeps": -1}, "substeps"),
        ("substeps NaN", {"substeps": NAN}, "substeps"),
        ("substeps True", {"substeps": True}, "substeps"),
        ("dict references", {"references": GOOD}, "references"),
        ("None references", {"references": None}, "references"),
        ("text references", {"references": "abc"}, "references"),
        ("max_state 0", {"max_state": 0.0}, "max_state"),
        ("max_state NaN", {"max_state": NAN}, "max_state"),
        ("progress 'foo'", {"progress": "foo"}, "progress"),
        ("controller 'pd'", {"controller": "pd"}, "controller"),
        ("system 'arm'", {"system": "arm"}, "system")]:
    case(f"simulate({label})", lambda kwargs=kwargs: sim(**kwargs), field)

# outputs checked by simulate (task 'bad' on the cart-arm)
_Z = np.zeros


def _jac_cart(q):
    J = _Z(np.shape(q)[:-1] + (1, 3))
    J[..., 0, 0] = 1.0
    return J


for label, output in [
        ("h of the wrong dimension", Output(lambda q: np.asarray(q)[..., :2], 1)),
        ("h not batched (q[0])", Output(lambda q: np.array([q[0]]), 1)),
        ("h not batched (sum)", Output(lambda q: np.array([q[0] + q[1]]), 1)),
        ("h returns a list", Output(lambda q: [np.asarray(q)[..., 0]], 1)),
        ("h with np.abs", Output(lambda q: np.abs(np.asarray(q)[..., :1] - 1.0), 1)),
        ("h with np.linalg.norm", Output(lambda q: np.linalg.norm(np.asarray(q)[..., :2], axis=-1, keepdims=True), 1)),
        ("h with a comparison", Output(lambda q: np.where(q[..., :1] > 0, q[..., :1], -q[..., :1]), 1)),
        ("h with math.sin", Output(lambda q: np.array([math.sin(q[0])]), 1)),
        ("h raises", Output(lambda q: 1 / 0, 1)),
        ("h returns NaN", Output(lambda q: np.full(np.shape(q)[:-1] + (1,), NAN), 1)),
        ("h returns text", Output(lambda q: np.full(np.shape(q)[:-1] + (1,), "a"), 1)),
        ("wrong closed-form J", Output(lambda q: np.asarray(q)[..., :1], 1,
                                       jacobian=lambda q: _Z(np.shape(q)[:-1] + (1, 3)))),
        ("J of the wrong shape", Output(lambda q: np.asarray(q)[..., :1], 1, jacobian=lambda q: _Z((3, 3)))),
        ("wrong closed-form Jdot dq", Output(lambda q: np.asarray(q)[..., 1:2] ** 2, 1,
                                             jacobian=lambda q: np.stack([_Z(np.shape(q)[:-1]),
                                                                          2 * np.asarray(q)[..., 1],
                                                                          _Z(np.shape(q)[:-1])], -1)[..., None, :],
                                             jdot_dq=lambda q, dq: _Z(np.shape(q)[:-1] + (1,)))),
        ("Jdot dq of the wrong shape", Output(lambda q: np.asarray(q)[..., :1], 1, jacobian=_jac_cart,
                                              jdot_dq=lambda q, dq: _Z(3)))]:
    case(f"simulate(output: {label})", with_output(output), "bad.output")

# the same check when a controller takes its first step outside simulate
for name, make in [("pd", PDLaw), ("nominal", MinNormLaw), ("pointwise", PointwiseCLFQP), ("mpc", LexMPC)]:
    for label, output in [("h with np.abs", Output(lambda q: np.abs(np.asarray(q)[..., :1] - 1.0), 1)),
                          ("h not batched (q[0])", Output(lambda q: np.array([q[0]]), 1))]:
        def first_step(make=make, output=output):
            spec = Hierarchy([[Task("bad", output)]])
            return make(ARM, spec).step(0.0, X0, References(spec, {"bad": [0.0]}))
        case(f"{name}.step(output: {label})", first_step, "bad.output")

# load_problem with overrides as a dict
for overrides, field in [
        ({"m0": True}, "m0"), ({"m0": False}, "m0"), ({"m0": np.bool_(True)}, "m0"),
        ({"m0": NAN}, "m0"), ({"m0": INF}, "m0"), ({"m0": -1}, "m0"), ({"m0": "abc"}, "m0"),
        ({"m0": None}, "m0"), ({"m0": [1.0]}, "m0"), ({"m0": 10**400}, "m0"),
        ({"m0": 1j}, "m0"), ({"m0": np.array([1.0, 2.0])}, "m0"), ({"m0": np.float64(NAN)}, "m0"),
        ({"q0": [0, 0]}, "q0"), ({"q0": [0, 0, 0, 0]}, "q0"), ({"q0": np.array([NAN, 0, 0])}, "q0"),
        ({"q0": [True, 0, 0]}, "q0"), ({"q0": np.array([True, False, True])}, "q0"),
        ({"q0": None}, "q0"), ({"q0": {"a": 1}}, "q0"), ({"q0": "abc"}, "q0"),
        ({"q0": [[0, 0, 0]]}, "q0"), ({"q0": [0, INF, 0]}, "q0"),
        ({"u_max": [True, 1, 1]}, "u_max"), ({"u_max": 0}, "u_max"), ({"u_max": [1, -1, 1]}, "u_max"),
        ({"u_max": NAN}, "u_max"),
        ({"setpoints": [[0, 1, 2]]}, "setpoints"),
        ({"setpoints": np.array([[0, 0, 0, 0, 0], [0, 1, 1, 1, 1]])}, "setpoints"),
        ({"setpoints": [[NAN, 0, 0, 0, 0]]}, "setpoints"),
        ({"substeps": 2.5}, "substeps"), ({"substeps": True}, "substeps"),
        ({"substeps": np.float64(0)}, "substeps"),
        ({"duration": 0.001}, "duration"), ({"duration": -1}, "duration"),
        ({"dt": INF}, "dt"), ({"eps.cart": 0}, "eps.cart"), ({"nu.ee": NAN}, "nu.ee"),
        ({"foo": 1}, "foo")]:
    case(f"load_problem('cart-arm', {overrides!r:.60})",
         lambda overrides=overrides: load_problem("cart-arm", overrides), field)
for overrides, field in [({"n": 2.5}, "n"), ({"n": True}, "n"), ({"n": 0}, "n"), ({"n": NAN}, "n"), ({"n": 51}, "n"),
                         ({"q0": [0, 0, 0]}, "q0"), ({"m": 0}, "m")]:
    case(f"load_problem('cart-chain', {overrides!r})",
         lambda overrides=overrides: load_problem("cart-chain", overrides), field)
for label, call, fields in [
        ("unknown problem", lambda: load_problem("nope"), ("problem",)),
        ("text overrides", lambda: load_problem("cart-arm", "m0=3"), ("overrides", "--set")),
        ("number overrides", lambda: load_problem("cart-arm", 5), ("overrides", "--set")),
        ("a key twice", lambda: load_problem("cart-arm", ["m0=1", "m0=2"]), ("--set",)),
        ("no '='", lambda: load_problem("cart-arm", ["m0"]), ("--set",)),
        ("pairs", lambda: load_problem("cart-arm", [("m0", 3)]), ("--set", "overrides"))]:
    case(f"load_problem({label})", call, *fields)


# ----- the check ---------------------------------------------------------------------------------

def names_field(field: object, expected: tuple[str, ...]) -> bool:
    """``field`` is one of ``expected``: the same, NAME.part, NAME[k], or one of a comma-separated list."""
    if not isinstance(field, str):
        return False
    names = {field, *(f.strip() for f in field.split(","))}
    return any(f == e or f.startswith(e + ".") or f.startswith(e + "[") for f in names for e in expected)


@pytest.fixture
def no_solver(monkeypatch):
    """Every QP solve replaced by a recorder that raises AssertionError; the spy's steps reset."""
    import cvxpy
    calls: list[str] = []

    def forbid(name):
        def called(*args, **kwargs):
            calls.append(name)
            raise AssertionError(f"{name} was called: the input was not refused before solving")
        return called

    monkeypatch.setattr(lexmpc.qp.solver.QPSolver, "solve", forbid("QPSolver.solve"))
    monkeypatch.setattr(cvxpy.Problem, "solve", forbid("cvxpy.Problem.solve"))
    Spy.steps = 0
    return calls


def test_corpus_size():
    ids = [c.id for c in CASES]
    assert len(set(ids)) == len(ids), sorted({i for i in ids if ids.count(i) > 1})
    assert len(CASES) >= MIN_CORPUS


@pytest.mark.filterwarnings("ignore::RuntimeWarning")      # NaN arithmetic of the bad inputs themselves
@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in CASES])
def test_malformed_input_is_refused(case, no_solver):
    try:
        case.call()
    except SpecError as exc:
        assert names_field(exc.field, case.fields), f"field {exc.field!r}, expected one of {case.fields}: {exc}"
    except Exception as exc:                   # a raw exception is a bug, whatever it says
        pytest.fail(f"raw {type(exc).__name__} instead of SpecError: {exc}")
    else:
        pytest.fail(f"accepted (the spy controller stepped {Spy.steps} times)")
    assert no_solver == [], f"solved before refusing: {no_solver}"
    assert Spy.steps == 0, "the simulation started before the input was refused"


def test_whole_float_dimension_of_a_clf_is_accepted():
    """Not a malformed input: the dimension 2.0 is a whole number by the library's own rule."""
    assert ResClf(2.0, 1.0).m == 2
