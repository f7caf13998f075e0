"""Named parameters and ``--set KEY=VALUE`` strings: parsing, broadcasting and shape checks."""
import math

import numpy as np
import pytest

from lexmpc import Parameters, SpecError, UnknownNameError, load_problem
from lexmpc.problem.parameters import parse_value
from lexmpc.problems.cart_arm import DEFAULTS


def params():
    return Parameters(DEFAULTS)


@pytest.mark.parametrize("text, value", [("3", 3), ("-2.5e-3", -2.5e-3), ("pi/6", math.pi / 6),
                                         ("2**3 - 1", 7), ("[0, pi/6, pi/3]", [0, math.pi / 6, math.pi / 3]),
                                         ("(1, -2)", [1, -2]), ("[[0, 0.5], [10, -0.5]]", [[0, 0.5], [10, -0.5]]),
                                         (" inf ", math.inf), ("-e", -math.e)])
def test_parse_value(text, value):
    np.testing.assert_allclose(parse_value(text, "k"), value, rtol=1e-15)


@pytest.mark.parametrize("text", ["", "[0, foo]", "__import__('os')", "1/0", "'abc'", "[1, 2", "x.y", "True and 1"])
def test_parse_value_rejects(text):
    with pytest.raises(SpecError) as info:
        parse_value(text, "q0")
    assert info.value.field == "q0"


def test_set_strings_parse():
    p = params().update(["q0=[0, pi/6, pi/3]", "u_max=20", "m0 = 3.5", "kp=2*2", "l1=0.3"])
    np.testing.assert_allclose(p["q0"], [0.0, math.pi / 6, math.pi / 3], rtol=1e-15)
    assert p["u_max"] == [20.0, 20.0, 20.0]                     # a scalar fills a vector
    assert p["m0"] == 3.5 and p["kp"] == 4.0 and p["l1"] == 0.3  # None (derived) accepts a number
    assert p.overridden == ["q0", "u_max", "m0", "kp", "l1"]
    assert p.defaults["m0"] == 2.0                             # defaults untouched


def test_overrides_reach_the_problem():
    problem = load_problem("cart-arm", ["m0=3", "u_max=[20, 10, 10]", "q0=[0.1, pi/4, pi/2]", "duration=5"])
    arm = problem.system
    assert arm.m0 == 3.0 and arm.M11 == 5.0
    lo, hi = arm.input_bounds()
    np.testing.assert_array_equal(hi, [20.0, 10.0, 10.0])
    np.testing.assert_array_equal(lo, [-20.0, -10.0, -10.0])
    np.testing.assert_allclose(problem.scenario.q0, [0.1, math.pi / 4, math.pi / 2])
    assert problem.scenario.duration == 5.0
    # set-points are relative to y(x(0)): the first cart set-point is p0 + 0.5
    assert problem.scenario.setpoints["cart"](0.0)[0] == pytest.approx([0.6])


def test_setpoint_table_may_change_rows_not_width():
    p = params().update(["setpoints=[[0, 0.5, 0.3, -0.3, 0.0]]"])
    assert p["setpoints"] == [[0.0, 0.5, 0.3, -0.3, 0.0]]
    with pytest.raises(SpecError) as info:
        params().update(["setpoints=[[0, 0.5, 0.3]]"])
    assert info.value.field == "setpoints"


@pytest.mark.parametrize("item, field", [("q0=[1, 2]", "q0"), ("q0=[1, 2, 3, 4]", "q0"),
                                         ("q0=[[1, 2, 3]]", "q0"), ("u_max=[1, 2]", "u_max"),
                                         ("m0=[1, 2]", "m0"), ("kp=[3]", "kp"), ("setpoints=1", "setpoints"),
                                         ("setpoints=[1, 2, 3, 4, 5]", "setpoints"), ("q0=[0, nan, 0]", "q0")])
def test_shape_mismatch_raises(item, field):
    with pytest.raises(SpecError) as info:
        params().update([item])
    assert info.value.field == field


@pytest.mark.parametrize("key, value", [("m0", True), ("m0", "abc"), ("m0", float("nan")), ("q0", [0, None, 0])])
def test_bad_values_raise(key, value):
    with pytest.raises(SpecError) as info:
        params().set(key, value)
    assert info.value.field == key


def test_unknown_key_and_missing_equals():
    with pytest.raises(UnknownNameError) as info:
        params().update(["nope=1"])
    assert info.value.name == "nope"
    with pytest.raises(SpecError) as info:
        params().update(["m0"])
    assert info.value.field == "--set"


def test_as_dict_round_trip():
    p = params().update({"q0": np.array([0.0, 0.1, 0.2])})
    d = p.as_dict()
    assert d["q0"] == [0.0, 0.1, 0.2] and isinstance(d["q0"], list)
    assert set(d) == set(DEFAULTS)
