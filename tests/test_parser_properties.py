"""Properties of the parameter parser and checker (lexmpc/problem/parameters.py), by hypothesis.

``parse_value(text, field)`` reads a number or a (nested) list of numbers from text, with ``pi``,
``e``, ``inf`` and arithmetic in floating point; anything else is a SpecError naming the field.
``check_value(field, default, value, rule)`` checks a value against its default's shape and its
:class:`Rule`. The example counts are kept modest so the file runs in a few seconds.
"""

from __future__ import annotations

import math
import operator

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from lexmpc import SpecError
from lexmpc.problem.parameters import Rule, check_value, parse_value

FAST = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])

finite = st.floats(allow_nan=False, allow_infinity=False)
small = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False, allow_infinity=False)


def same(a: object, b: object) -> bool:
    """Equal floats (NaN equal to NaN, the sign of zero kept) or equal nested lists of them."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
    return False


def only_floats(value: object) -> bool:
    """A float, or a (nested) list of floats: what parse_value promises to return."""
    if isinstance(value, list):
        return all(only_floats(v) for v in value)
    return type(value) is float


# ----- parse_value ---------------------------------------------------------------------------------

@FAST
@given(finite)
@example(-0.0)
@example(5e-324)
@example(1.7976931348623157e308)
@example(-1.7976931348623157e308)
def test_repr_of_a_finite_float_parses_back(x):
    assert same(parse_value(repr(x), "k"), x)


@FAST
@given(st.lists(finite, max_size=12))
def test_lists_of_floats_round_trip(xs):
    assert same(parse_value(repr(xs), "k"), xs)


@FAST
@given(st.lists(st.lists(finite, min_size=1, max_size=5), min_size=1, max_size=5))
def test_tables_of_floats_round_trip(rows):
    assert same(parse_value(repr(rows), "k"), rows)
    assert same(parse_value(str(tuple(tuple(r) for r in rows)), "k"), rows)      # tuples read as lists


@FAST
@given(st.integers(min_value=-10**300, max_value=10**300))
def test_whole_numbers_parse_as_their_float(n):
    assert same(parse_value(str(n), "k"), float(n))


@FAST
@given(st.integers(min_value=10**309, max_value=10**400) | st.integers(min_value=-10**400, max_value=-10**309))
def test_an_integer_too_large_for_a_float_is_refused(n):
    with pytest.raises(SpecError) as info:
        parse_value(str(n), "big")
    assert info.value.field == "big"


def parses_or_refuses(text: str) -> None:
    """parse_value either returns floats or raises a SpecError naming the field, nothing else."""
    try:
        value = parse_value(text, "key")
    except SpecError as exc:
        assert exc.field == "key"
        assert str(exc).startswith("key: ")
    else:
        assert only_floats(value), value


@FAST
@given(st.text())
@example("")
@example("\x00")
@example("[" * 300 + "]" * 300)
@example("9" * 10_001)
@example("9 ** 9 ** 9")
@example("(-8) ** 0.5")
@example("__import__('os').getpid()")
@example("True")
def test_any_text_parses_or_is_refused(text):
    parses_or_refuses(text)


_LEAVES = st.one_of(st.integers(-10**6, 10**6).map(str), finite.map(repr), small.map(repr),
                    st.sampled_from(["pi", "e", "inf", "nan", "x", "True", "None", "0", "0.0", "1e400", "10**400",
                                     "'a'", "3j", "...", "-0.0"]))


def _combine(children):
    binary = st.tuples(children, st.sampled_from(["+", "-", "*", "/", "**", "%", "//", "@", "<", "and", ","]),
                       children).map(lambda t: f"{t[0]} {t[1]} {t[2]}")
    unary = st.tuples(st.sampled_from(["-", "+", "not ", "~"]), children).map("".join)
    return st.one_of(binary, unary, children.map(lambda c: f"({c})"),
                     st.lists(children, max_size=4).map(lambda cs: "[" + ", ".join(cs) + "]"),
                     children.map(lambda c: f"abs({c})"))


expressions = st.recursive(_LEAVES, _combine, max_leaves=12)


@FAST
@given(expressions)
def test_arithmetic_expressions_parse_or_are_refused(text):
    parses_or_refuses(text)


# arithmetic of small floats against Python's own float arithmetic

_OPS = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv, "**": operator.pow}


def _tree(children):
    return st.one_of(st.tuples(st.sampled_from(sorted(_OPS)), children, children),
                     st.tuples(st.just("neg"), children))


trees = st.recursive(small | st.integers(-20, 20), _tree, max_leaves=8)


def text_of(tree) -> str:
    """The expression, fully parenthesized (negative leaves too), so that its structure is the tree's."""
    if not isinstance(tree, tuple):
        return f"({tree!r})" if tree < 0 or repr(tree).startswith("-") else repr(tree)
    if tree[0] == "neg":
        return f"(-{text_of(tree[1])})"
    return f"({text_of(tree[1])} {tree[0]} {text_of(tree[2])})"


def value_of(tree) -> float:
    """Python's float arithmetic on the tree (every leaf a float, as parse_value reads it)."""
    if not isinstance(tree, tuple):
        return float(tree)
    if tree[0] == "neg":
        return -value_of(tree[1])
    result = _OPS[tree[0]](value_of(tree[1]), value_of(tree[2]))
    if isinstance(result, complex):          # a negative base to a fractional power
        raise TypeError("complex")
    return float(result)


@FAST
@given(trees)
@example(("/", 1.0, 0))
@example(("**", 0.0, -1))
@example(("**", -8.0, 0.5))
@example(("**", 10.0, 400))
@example(("*", ("**", 10.0, 200), ("**", 10.0, 200)))
def test_arithmetic_agrees_with_python_floats(tree):
    text = text_of(tree)
    try:
        expected = value_of(tree)
    except (ZeroDivisionError, OverflowError, TypeError):
        with pytest.raises(SpecError):
            parse_value(text, "k")
        return
    assert same(parse_value(text, "k"), expected), text


@FAST
@given(small, small)
def test_names_are_their_constants(a, b):
    assert parse_value("pi", "k") == math.pi and parse_value("e", "k") == math.e
    assert parse_value("inf", "k") == math.inf and parse_value("-inf", "k") == -math.inf
    assert same(parse_value(f"[{a!r}, pi * {b!r}]", "k"), [a, math.pi * b])


# ----- check_value ---------------------------------------------------------------------------------

bounds = st.one_of(st.none(), st.floats(-1e6, 1e6, allow_nan=False))
rules = st.builds(Rule, minimum=bounds, exclusive=st.booleans(), maximum=bounds, integer=st.booleans(),
                  infinite=st.booleans())
rules_or_none = st.none() | rules


@st.composite
def default_and_value(draw, elements=finite):
    """A default (a number, None, a vector or a table) and a value of its shape drawn from ``elements``."""
    shape = draw(st.sampled_from(["scalar", "derived", "vector", "table"]))
    if shape in ("scalar", "derived"):
        default = None if shape == "derived" else draw(finite)
        return default, draw(elements)
    if shape == "vector":
        k = draw(st.integers(1, 5))
        return draw(st.lists(finite, min_size=k, max_size=k)), draw(st.lists(elements, min_size=k, max_size=k))
    width = draw(st.integers(1, 4))
    row = st.lists(finite, min_size=width, max_size=width)
    default = draw(st.lists(row, min_size=1, max_size=3))
    value = draw(st.lists(st.lists(elements, min_size=width, max_size=width), min_size=1, max_size=4))
    return default, value


def entries(value) -> list[float]:
    return np.asarray(value, dtype=float).ravel().tolist()


def with_one(value, new):
    """``value`` with its first entry replaced by ``new``."""
    if isinstance(value, list):
        return [with_one(value[0], new), *value[1:]]
    return new


@FAST
@given(default_and_value(), rules_or_none)
def test_nan_is_never_accepted(pair, rule):
    default, value = pair
    for bad in (math.nan, np.float64("nan")):
        with pytest.raises(SpecError) as info:
            check_value("k", default, with_one(value, bad), rule)
        assert info.value.field == "k"


@FAST
@given(default_and_value(), rules_or_none, st.sampled_from([True, False, np.True_, np.False_]))
def test_booleans_are_never_accepted(pair, rule, flag):
    default, value = pair
    for bad in (with_one(value, flag), flag):
        with pytest.raises(SpecError) as info:
            check_value("k", default, bad, rule)
        assert info.value.field == "k"
    with pytest.raises(SpecError):
        check_value("k", default, np.full(np.shape(value), bool(flag)), rule)      # a boolean array


def within(rule: Rule | None, x: float) -> bool:
    """A finite entry x meets the rule."""
    if rule is None:
        return True
    if rule.minimum is not None and (x <= rule.minimum if rule.exclusive else x < rule.minimum):
        return False
    if rule.maximum is not None and x > rule.maximum:
        return False
    return not rule.integer or (x == round(x) and abs(x) <= 2.0**53)   # whole numbers exact in a float


@FAST
@given(default_and_value(), rules_or_none)
def test_finite_values_are_accepted_exactly_within_their_rule(pair, rule):
    default, value = pair
    ok = all(within(rule, x) for x in entries(value))
    try:
        out = check_value("k", default, value, rule)
    except SpecError as exc:
        assert exc.field == "k"
        assert not ok, f"refused although within {rule}: {exc}"
        return
    assert ok, f"accepted {value} outside {rule}"
    assert entries(out) == entries(value)
    assert all(within(rule, x) for x in entries(out))


@pytest.mark.parametrize("default, value", [([0.0], [2.0**63]), ([0.0, 0.0], [1.0, 1e19]), ([[0.0]], [[-1e300]]),
                                            (0.0, 2.0**53 + 2)])
def test_a_whole_number_beyond_two_to_the_53_is_refused(default, value):
    """Beyond 2**53 a float no longer holds every whole number: refused, never wrapped or rounded."""
    with pytest.raises(SpecError, match="at most 2\\*\\*53"):
        check_value("k", default, value, Rule(integer=True))


whole = st.integers(-10**6, 10**6).map(float)


@FAST
@given(default_and_value(elements=whole), bounds, bounds)
def test_a_whole_number_rule_returns_ints(pair, minimum, maximum):
    default, value = pair
    rule = Rule(minimum=minimum, maximum=maximum, integer=True)
    try:
        out = check_value("k", default, value, rule)
    except SpecError:
        assert not all(within(rule, x) for x in entries(value))
        return
    flat = [out] if not isinstance(out, list) else np.asarray(out, dtype=object).ravel().tolist()
    assert all(type(x) is int for x in flat), out
    assert [float(x) for x in flat] == entries(value)


@FAST
@given(default_and_value(), st.sampled_from([math.inf, -math.inf]), rules_or_none)
def test_inf_is_accepted_only_where_the_rule_or_the_default_allows_it(pair, inf, rule):
    default, value = pair
    allowed = (rule is not None and rule.infinite) or (
        default is not None and bool(np.any(np.isinf(np.asarray(default, dtype=float)))))
    assume(not allowed)                                 # the defaults drawn here are finite
    with pytest.raises(SpecError):
        check_value("k", default, with_one(value, inf), rule)


@FAST
@given(st.integers(1, 5), st.floats(-1e6, 1e6, allow_nan=False), st.booleans())
def test_minus_inf_never_passes_a_minimum_of_an_infinite_rule(k, minimum, exclusive):
    rule = Rule(minimum=minimum, exclusive=exclusive, infinite=True)
    with pytest.raises(SpecError):
        check_value("k", [math.inf] * k, [-math.inf] * k, rule)


@pytest.mark.parametrize("default, value, rule", [
    ([math.inf] * 3, [-math.inf, 1.0, 1.0], Rule(minimum=0.0)),
    ([math.inf, math.inf], [-math.inf, -math.inf], Rule(minimum=0.0, exclusive=True)),
    (math.inf, -math.inf, Rule(minimum=-5.0)),
])
def test_minus_inf_never_passes_a_minimum_where_the_default_holds_inf(default, value, rule):
    with pytest.raises(SpecError):
        check_value("k", default, value, rule)


@FAST
@given(default_and_value(), rules_or_none)
def test_a_value_too_large_for_a_float_is_refused(pair, rule):
    default, value = pair
    with pytest.raises(SpecError) as info:
        check_value("k", default, with_one(value, 10**400), rule)
    assert info.value.field == "k"
