"""Bad input raises the library's own SpecError (naming the field) before anything is solved."""
import copy

import numpy as np
import pytest

from lexmpc import (
    Constant,
    Controller,
    Hierarchy,
    LexMPCError,
    References,
    SpecError,
    StepResult,
    Steps,
    Task,
    UnknownNameError,
    load_problem,
)


class Spy(Controller):
    """Records whether the simulator ever asked for an input."""

    name = "spy"

    def __init__(self):
        self.calls = 0

    def step(self, t, x, refs):
        self.calls += 1
        return StepResult(u=np.zeros(3))


def fresh(**overrides):
    return load_problem("cart-arm", {"duration": 0.1, **overrides})


def raises_before_solving(problem, field, exc=SpecError):
    spy = Spy()
    with pytest.raises(exc) as info:
        problem.simulate(spy, progress=False)
    assert spy.calls == 0
    assert info.value.field == field
    return info.value


def test_spec_error_is_the_library_exception():
    assert issubclass(SpecError, LexMPCError) and issubclass(UnknownNameError, SpecError)


# ----- states and initial conditions -------------------------------------------------------------

@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state(arm, bad):
    x = np.zeros(6)
    x[4] = bad
    with pytest.raises(SpecError) as info:
        arm.check_state(x)
    assert info.value.field == "x"


def test_wrong_size_state(arm):
    with pytest.raises(SpecError) as info:
        arm.check_state(np.zeros(5), field="x0")
    assert info.value.field == "x0"


@pytest.mark.parametrize("field, value", [("q0", [np.nan, 0.0, 0.0]), ("dq0", [0.0, np.inf, 0.0]),
                                          ("q0", [0.0, 0.0]), ("q0", [0.0, 0.0, 0.0, 0.0]),
                                          ("dq0", [[0.0, 0.0, 0.0]])])
def test_bad_initial_state_in_scenario(field, value):
    problem = fresh()
    setattr(problem.scenario, field, value)
    raises_before_solving(problem, field)


@pytest.mark.parametrize("value", [[np.nan, 0.0, 0.0], [0.0, 0.0], "[0, pi/6]"])
def test_bad_q0_parameter(value):
    with pytest.raises(SpecError) as info:
        load_problem("cart-arm", {"q0": value})
    assert info.value.field == "q0"


@pytest.mark.parametrize("field, value", [("dt", 0.0), ("dt", -0.02), ("duration", 0.0), ("substeps", 0)])
def test_bad_sampling(field, value):
    problem = fresh()
    setattr(problem.scenario, field, value)
    raises_before_solving(problem, field)


def test_fractional_substeps_rejected():
    """substeps must be a whole number: 2.5 must not be silently truncated to 2."""
    with pytest.raises(SpecError) as info:
        problem = load_problem("cart-arm", {"duration": 0.1, "substeps": 2.5})
        problem.simulate(Spy(), progress=False)
    assert info.value.field == "substeps"


# ----- set-points ---------------------------------------------------------------------------------

def test_unknown_task_in_setpoints(problem):
    schedules = {t.name: Constant(np.zeros(t.dim)) for t in problem.hierarchy.tasks}
    schedules["elbow"] = Constant([0.0])
    with pytest.raises(UnknownNameError) as info:
        References(problem.hierarchy, schedules)
    assert info.value.field == "setpoints" and info.value.name == "elbow"
    assert set(info.value.valid) == {"cart", "ee", "theta1"}
    p = fresh()
    p.scenario.setpoints = schedules
    err = raises_before_solving(p, "setpoints", UnknownNameError)
    assert err.name == "elbow"


def test_missing_setpoint(problem):
    schedules = {"cart": Constant([0.0]), "ee": Constant([0.0, 1.0])}
    with pytest.raises(SpecError) as info:
        References(problem.hierarchy, schedules)
    assert info.value.field == "setpoints.theta1"


@pytest.mark.parametrize("value", [[0.0], [0.0, 1.0, 2.0], Steps([0.0, 1.0], [[0.0], [1.0]])])
def test_setpoint_of_wrong_dimension(problem, value):
    schedules = {"cart": Constant([0.0]), "ee": value, "theta1": Constant([0.0])}
    with pytest.raises(SpecError) as info:
        References(problem.hierarchy, schedules)
    assert info.value.field == "setpoints.ee"
    p = fresh()
    p.scenario.setpoints = schedules
    raises_before_solving(p, "setpoints.ee")


def test_non_finite_setpoint(problem):
    with pytest.raises(SpecError) as info:
        References(problem.hierarchy, {"cart": [np.nan], "ee": [0.0, 1.0], "theta1": [0.0]})
    assert info.value.field == "setpoints.cart"


@pytest.mark.parametrize("times, values, field", [([0.0, 0.0], [[1.0], [2.0]], "sp.times"),
                                                  ([1.0, 2.0], [[1.0], [2.0]], "sp.times"),
                                                  ([0.0, 1.0], [[1.0]], "sp.values"),
                                                  ([0.0, 1.0], [[1.0], [np.nan]], "sp.values")])
def test_bad_steps(times, values, field):
    with pytest.raises(SpecError) as info:
        Steps(times, values, field="sp")
    assert info.value.field == field


# ----- tasks and hierarchy ------------------------------------------------------------------------

@pytest.mark.parametrize("eps", [0.0, -3.0, np.nan])
def test_eps_not_positive(arm, eps):
    with pytest.raises(SpecError) as info:
        Task("cart", arm.cart_position(), clf_epsilon=eps)
    assert info.value.field == "cart.clf_epsilon"


def test_eps_parameter_not_positive():
    with pytest.raises(SpecError) as info:
        load_problem("cart-arm", {"eps.ee": 0.0})
    assert "eps" in info.value.field and "ee" in info.value.field


@pytest.mark.parametrize("kw, field", [(dict(cost_weight=0.0), "cart.cost_weight"),
                                       (dict(slack_weight=-1.0), "cart.slack_weight"),
                                       (dict(clf_state_weight=np.eye(3)), "cart.clf_state_weight"),
                                       (dict(clf_state_weight=[[1.0, 2.0], [2.0, 1.0]]), "cart.clf_state_weight")])
def test_bad_task_fields(arm, kw, field):
    with pytest.raises(SpecError) as info:
        Task("cart", arm.cart_position(), **kw)
    assert info.value.field == field


@pytest.mark.parametrize("name", ["", "a b", "a.b", "a=b", 3])
def test_bad_task_name(arm, name):
    with pytest.raises(SpecError) as info:
        Task(name, arm.cart_position())
    assert info.value.field == "task.name"


def test_empty_level(problem):
    h = problem.hierarchy
    with pytest.raises(SpecError) as info:
        Hierarchy([[h["cart"]], [], [h["theta1"]]])
    assert info.value.field == "hierarchy.levels[2]"
    for empty in ([], None):
        with pytest.raises(SpecError) as info:
            Hierarchy(empty)
        assert info.value.field == "hierarchy.levels"


def test_duplicate_task_and_non_task(problem):
    h = problem.hierarchy
    with pytest.raises(SpecError) as info:
        Hierarchy([[h["cart"]], [h["cart"]]])
    assert info.value.field == "hierarchy.levels[2]"
    with pytest.raises(SpecError) as info:
        Hierarchy([[h["cart"], "ee"]])
    assert info.value.field == "hierarchy.levels[1]"


def test_unknown_task_lookup(problem):
    with pytest.raises(UnknownNameError) as info:
        problem.hierarchy["elbow"]
    assert info.value.field == "task" and info.value.name == "elbow"


# ----- names: parameters, problems, controllers ---------------------------------------------------

def test_unknown_parameter_key():
    with pytest.raises(UnknownNameError) as info:
        load_problem("cart-arm", {"nope": 1})
    assert info.value.name == "nope"
    assert "q0" in info.value.valid and "nope" in str(info.value)


def test_unknown_problem():
    with pytest.raises(UnknownNameError) as info:
        load_problem("cart-pole-on-mars")
    assert info.value.field == "problem" and info.value.name == "cart-pole-on-mars"
    assert "cart-arm" in info.value.valid


def test_unknown_controller(problem):
    with pytest.raises(UnknownNameError) as info:
        problem.controller("lqr")
    assert info.value.field == "controller" and info.value.name == "lqr"
    assert {"pd", "nominal"} <= set(info.value.valid)


def test_valid_problem_still_runs():
    """The happy path for the checks above: a deep copy of a good problem simulates."""
    p = copy.deepcopy(fresh())
    spy = Spy()
    log = p.simulate(spy, progress=False)
    assert spy.calls == 5 and len(log.t) == 5


@pytest.mark.parametrize("name", ["pd", "nominal", "pointwise", "mpc"])
def test_controllers_reject_a_bad_state_before_solving(name):
    problem = load_problem("cart-arm")
    ctrl = problem.controller(name)
    refs = problem.references()
    for bad in (np.array([0.0, np.nan, 0.0, 0.0, 0.0, 0.0]), np.zeros(5)):
        with pytest.raises(SpecError) as info:
            ctrl.step(0.0, bad, refs)
        assert info.value.field == "x"
