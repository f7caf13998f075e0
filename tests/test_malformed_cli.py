"""A generated corpus of malformed command lines: each is refused cleanly, before anything runs.

Every input goes through ``lexmpc.cli.main(argv)`` in-process. A refusal is exit status 2 with
``lexmpc: error: FIELD: ...`` on stderr, where FIELD is the key or option the user wrote (or KEY.part,
e.g. ``setpoints.times``; a comma-separated list of fields may name it among others); argparse's
own refusals (SystemExit(2)) count too and must name the option. No traceback may appear, and
neither the simulator nor any QP solver may have been called (they are replaced by functions that
record the call and raise AssertionError).

The bad values of every parameter key are generated from a hand-written table of what each key of
the cart-arm, point-mass, cart-chain and planar-circle problems accepts (``SPECS``, read from
problems/*.py and lexmpc/problem/parameters.py); ``test_specs_cover_every_key`` keeps the table in
step with the plugins, so a new key cannot go untested. A plain number given for a vector key fills
the vector (documented: ``u_max=20``), so numbers are generated for vectors only where the filled
vector breaks the key's rule.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import pytest

import lexmpc.cli
import lexmpc.problem.problem
import lexmpc.qp.solver
import lexmpc.simulation
from lexmpc.problem.discovery import plugins

PROBLEMS = ("cart-arm", "point-mass", "cart-chain", "planar-circle")
MIN_CORPUS = 300


# ----- what each key accepts (hand-written from problems/*.py and parameters.py) ------------------

POSITIVE = "positive"            # > 0, finite
PHYSICAL = "physical"            # > 0, <= 1e12
NONNEG = "nonneg"                # >= 0, <= 1e12 (derived inertias)
BOUNDED = "bounded"              # |x| <= 1e12
FINITE = "finite"                # any finite number
COUNT = "count"                  # whole number >= 1
LINKS = "links"                  # whole number in 1..50


@dataclass(frozen=True)
class Vec:
    """A vector key of ``size`` entries: ``kind`` finite, bounded, bound (> 0 or inf), lower/upper (limits)."""

    size: int
    kind: str


TABLE5 = "table5"                # rows [t, 4 numbers]: the cart-arm's set-point table
REFERENCE = "reference"          # one of zero, gravity, nominal


@dataclass(frozen=True)
class PerInput:
    """A number or one per input (``nu`` of them): ``kind`` weight (>= 0, finite) or rate (> 0 or inf)."""

    nu: int
    kind: str

_SHARED = {"duration": POSITIVE, "dt": POSITIVE, "substeps": COUNT, "kp": POSITIVE, "kd": POSITIVE,
           "phi": POSITIVE, "pointwise_reference": REFERENCE}


def _rates(nu: int) -> dict[str, object]:
    return {"rate_weight": PerInput(nu, "weight"), "rate_max": PerInput(nu, "rate")}

SPECS: dict[str, dict[str, object]] = {
    "cart-arm": {
        "m0": PHYSICAL, "m1": PHYSICAL, "m2": PHYSICAL, "L1": PHYSICAL, "L2": PHYSICAL,
        "l1": PHYSICAL, "l2": PHYSICAL, "I1": NONNEG, "I2": NONNEG, "g": BOUNDED, "hc": BOUNDED,
        "u_max": Vec(3, "bound"), "q_min": Vec(3, "lower"), "q_max": Vec(3, "upper"), "dq_max": Vec(3, "bound"),
        "q0": Vec(3, "finite"), "dq0": Vec(3, "finite"), "setpoints": TABLE5, **_SHARED,
        **{f"{w}.{t}": POSITIVE for w in ("eps", "weight", "nu") for t in ("cart", "ee", "theta1")}, **_rates(3),
    },
    "point-mass": {
        "m": PHYSICAL, "q0": Vec(2, "finite"), "dq0": Vec(2, "finite"), "x_goal": FINITE,
        "position_goal": Vec(2, "finite"), **_SHARED,
        **{f"{w}.{t}": POSITIVE for w in ("eps", "weight", "nu") for t in ("x", "position")},
        "q_min": Vec(2, "lower"), "q_max": Vec(2, "upper"), "dq_max": Vec(2, "bound"), **_rates(2),
    },
    "cart-chain": {
        "n": LINKS, "m": PHYSICAL, "L": PHYSICAL, "g": BOUNDED, "q0": Vec(4, "finite"), "dq0": Vec(4, "finite"),
        "m0": PHYSICAL, **_SHARED, **_rates(4),
    },
    "planar-circle": {
        "n": LINKS, "m": PHYSICAL, "L": PHYSICAL, "g": BOUNDED, "centre": Vec(2, "bounded"), "radius": POSITIVE,
        "period": POSITIVE, "phase": BOUNDED, "posture": Vec(3, "finite"), **_SHARED,
        **{f"{w}.{t}": POSITIVE for w in ("eps", "weight") for t in ("ee", "posture")}, **_rates(3),
    },
}


def _scalar_values(kind: str) -> list[str]:
    """Texts that break a scalar key of ``kind`` (none of the scalar keys here allows inf)."""
    out = ["nan", "inf", "-inf", "10**400", "1e400", "True", "False", "[1.0, 2.0]", "[True, 1.0]"]
    out += {
        POSITIVE: ["0", "-1", "-0.0", "-1e-300"],
        PHYSICAL: ["0", "-1", "2e12"],
        NONNEG: ["-1", "-1e-9", "2e12"],
        BOUNDED: ["2e12", "-2e12"],
        FINITE: ["None", "[]"],
        COUNT: ["0", "-1", "2.5", "0.5", "1.0000001"],
        LINKS: ["0", "-1", "2.5", "51", "1e3"],
    }[kind]
    return out


def _lst(*entries: object) -> str:
    return "[" + ", ".join(str(e) for e in entries) + "]"


def _vector_values(vec: Vec) -> list[str]:
    """Texts that break a vector key: shapes, NaN, booleans, overflow, and what its kind refuses."""
    k, ok = vec.size, {"finite": 0.5, "bounded": 0.5, "bound": 1.0, "lower": -1.0, "upper": 1.0}[vec.kind]
    rest = [ok] * (k - 1)
    out = ["nan", _lst("nan", *rest), _lst(*rest, "nan"), _lst("True", *rest), _lst(*([False] * k)), "True",
           _lst(*([ok] * (k - 1))), _lst(*([ok] * (k + 1))), "[]", "[" + _lst(*([ok] * k)) + "]",
           _lst(ok, _lst(ok, ok)) if k == 2 else _lst(*rest[:-1], _lst(ok, ok), ok),
           _lst("10**400", *rest), "None", "'abc'"]
    if vec.kind in ("finite", "bounded"):
        out += ["inf", "-inf", _lst("inf", *rest), _lst(*rest, "-inf"), _lst("1e400", *rest), "1e400"]
    if vec.kind == "bounded":
        out += [_lst("2e12", *rest), "-2e12"]
    if vec.kind == "bound":                       # > 0, or inf for "no bound"
        out += ["0", "-1", "-inf", _lst(0, *(["inf"] * (k - 1))), _lst(-1, *rest), _lst("-inf", *rest),
                "-1e400", "1e400", _lst("1e400", *rest)]
    if vec.kind == "lower":                       # a lower limit may be -inf, never +inf or NaN
        out += ["inf", _lst("inf", *rest), "1e400", "-1e400", _lst("-1e400", *rest)]
    if vec.kind == "upper":
        out += ["-inf", _lst(*rest, "-inf"), "-1e400", "1e400", _lst("1e400", *rest)]
    return out


TABLE_VALUES = [
    "[[0, 0, 0, 0]]", "[[0, 0, 0, 0, 0, 0]]", "[[0, 0, 0, 0, 0], [10, 0, 0, 0]]", "[]", "[[]]", "5", "nan", "inf",
    "True", "[0, 0, 0, 0, 0]", "[[[0, 0, 0, 0, 0]]]", "[[nan, 0, 0, 0, 0]]", "[[0, 0, 0, 0, 0], [nan, 1, 1, 1, 1]]",
    "[[0, 0, 0, 0, 0], [inf, 1, 1, 1, 1]]", "[[-inf, 0, 0, 0, 0], [0, 1, 1, 1, 1]]",
    "[[0, 0, 0, 0, 0], [0, 1, 1, 1, 1]]", "[[0, 0, 0, 0, 0], [10, 1, 1, 1, 1], [5, 0, 0, 0, 0]]",
    "[[0, 0, 0, 0, 0], [10, 1, 1, 1, 1], [10, 0, 0, 0, 0]]", "[[1, 0, 0, 0, 0]]",
    "[[-1, 0, 0, 0, 0], [0, 1, 1, 1, 1]]", "[[0, nan, 0, 0, 0]]", "[[0, 0, inf, 0, 0]]", "[[0, 0, 0, -inf, 0]]",
    "[[0, 10**400, 0, 0, 0]]", "[[0, 0, 0, 0, 1e400]]", "[[True, 0, 0, 0, 0]]", "[[0, 0, 0, 0, False]]",
    "[[0, 0, 0, 0, 0], [1e400, 1, 1, 1, 1]]", "[[0, 0, 0, 0, 0], None]",
]


def _per_input_values(spec: PerInput) -> list[str]:
    """Texts that break a per-input key: NaN, booleans, overflow, texts, shapes, the wrong length."""
    ok = 0.01 if spec.kind == "weight" else 100.0
    rest = [ok] * (spec.nu - 1)
    out = ["nan", "True", "False", "10**400", "1e400", "None", "'abc'", "[]", f"[[{ok}]]", _lst(*rest, ok, ok),
           _lst(*rest) if spec.nu > 1 else _lst(ok, ok, ok), _lst("nan", *rest), _lst("True", *rest)]
    if spec.kind == "weight":
        out += ["-1", "-1e-9", "inf", "-inf", _lst(-1, *rest), _lst("inf", *rest)]
    else:
        out += ["0", "-1", "-inf", _lst(0, *rest), _lst("-inf", *rest)]
    return out


def key_values(spec: object) -> list[str]:
    if spec == TABLE5:
        return TABLE_VALUES
    if spec == REFERENCE:
        return ["foo", "", " ", "Zero", "GRAVITY", "0", "[zero]", "zero,gravity", "'zero'", "none"]
    if isinstance(spec, PerInput):
        return _per_input_values(spec)
    if isinstance(spec, Vec):
        return _vector_values(spec)
    return _scalar_values(str(spec))


# ----- the corpus ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One malformed command line; ``fields`` are the acceptable names of the refused field."""

    id: str
    argv: tuple[str, ...]
    fields: tuple[str, ...]


def run(problem: str, *extra: str, controller: str = "pd") -> tuple[str, ...]:
    """``lexmpc run PROBLEM --controller C --quiet --out TMP/out EXTRA...`` ({tmp}: the test's tmp_path)."""
    return ("run", problem, "--controller", controller, "--quiet", "--out", "{tmp}/out", *extra)


def build_corpus() -> list[Case]:
    cases: list[Case] = []

    def add(id_: str, argv: tuple[str, ...], *fields: str) -> None:
        cases.append(Case(id_, argv, fields))

    # every key of every problem, with the values that break its rule or its shape
    for problem in PROBLEMS:
        for key, spec in SPECS[problem].items():
            for text in key_values(spec):
                add(f"{problem}:{key}={text}", run(problem, "--set", f"{key}={text}"), key)

    # combinations of valid values that break a rule together
    add("cart-arm:q_min=q_max", run("cart-arm", "--set", "q_min=[0, 0, 0]", "--set", "q_max=[0, 0, 0]"),
        "q_min", "q_max")
    add("cart-arm:q_min>q_max", run("cart-arm", "--set", "q_min=[-1, 1, -1]", "--set", "q_max=[1, 0.5, 1]"),
        "q_min", "q_max")
    add("point-mass:q_min>q_max", run("point-mass", "--set", "q_min=2", "--set", "q_max=1"), "q_min", "q_max")
    add("cart-arm:dt=1,duration=0.4", run("cart-arm", "--set", "dt=1", "--set", "duration=0.4"), "duration", "dt")
    add("point-mass:dt>duration", run("point-mass", "--set", "dt=10"), "duration", "dt")
    add("cart-chain:n=2,q0 of 4", run("cart-chain", "--set", "n=2", "--set", "q0=[0, 0.1, 0.2, 0.3]"), "q0")
    add("cart-chain:n=5,q0 of 4", run("cart-chain", "--set", "n=5", "--set", "q0=[0, 0.1, 0.2, 0.3]"), "q0")
    add("cart-chain:n=4,dq0 of 4", run("cart-chain", "--set", "n=4", "--set", "dq0=[0, 1, 0, 0]"), "dq0")
    add("planar-circle:n=4,posture of 3", run("planar-circle", "--set", "n=4", "--set", "posture=[0.1, 0.2, 0.3]"),
        "posture")
    add("planar-circle:radius out of reach", run("planar-circle", "--set", "radius=10"), "radius")
    add("planar-circle:centre out of reach", run("planar-circle", "--set", "centre=[100, 100]"), "centre")

    # --set syntax: no '=', no key, unparsable text, names, strings, constants, calls, imports
    for item in ["m0", "m0 3", "", " ", "m0:3", "=3", " =3", "==3", " = "]:
        add(f"--set {item!r}", run("cart-arm", "--set", item), "--set")
    for text in ["", " ", "[1,", "1e", "1..2", "3 3", "pi pi", "1 +", "*[1]", "\x00", "1\n2", "1; 2", "9" * 10_001,
                 "[" * 300 + "]" * 300, "yield", "abc", "x", "os", "sys", "nan", "NaN", "Infinity", "math.pi",
                 "np.pi", "m1", "q0", "__builtins__", "'3'", '"3"', "b'3'", "f'{3}'", "r'3'", "True", "False",
                 "None", "...", "[True]", "abs(-3)", "float('3')", "int(3)", "print(1)", "exec('x = 1')", "eval('3')",
                 "(lambda: 3)()", "lambda: 3", "open('/etc/passwd')", "getattr(1, 'real')",
                 "__import__('os').getpid()", "__import__('os')", "import os", "from os import path",
                 "3 if True else 2", "1 < 2", "1 and 2", "not 0", "[x for x in [1]]", "{1: 2}", "{1}", "3j",
                 "1 + 2j", "5 % 3", "7 // 2", "1 << 2", "~1", "1 @ 2", "(-8) ** 0.5", "1 / 0", "0 ** -1",
                 "10.0 ** 400", "2 ** 10000", "9 ** 9 ** 9", "[1, 2][0]", "(1).real", "3 & 1"]:
        if text in key_values(SPECS["cart-arm"]["m0"]):
            continue                                # already in the corpus as a bad value of m0
        add(f"cart-arm:m0={text[:40]!r}{'...' if len(text) > 40 else ''}", run("cart-arm", "--set", f"m0={text}"),
            "m0")

    # unknown keys
    for key in ["foo", "M0", "m", "eps", "eps.foo", "eps.cart.x", "q_0", "m 0", "setpoint", "u_max.0"]:
        add(f"cart-arm:unknown key {key!r}", run("cart-arm", "--set", f"{key}=1"), key)
    for problem, key in [("point-mass", "m0"), ("cart-chain", "setpoints"), ("planar-circle", "nu.ee"),
                         ("planar-circle", "q0")]:
        add(f"{problem}:unknown key {key!r}", run(problem, "--set", f"{key}=1"), key)

    add("--set '--m0=1' (read by argparse as an option)", run("cart-arm", "--set", "--m0=1"), "--set")

    # a key given twice
    for a, b in [("m0=1", "m0=1"), ("m0=1", "m0=2"), ("m0=1", " m0 =2"), ("q0=[0, 0, 0]", "q0=[0, 0, 0]"),
                 ("eps.cart=1", "eps.cart=2"), ("setpoints=[[0, 0, 0, 0, 0]]", "setpoints=[[0, 1, 1, 1, 1]]")]:
        add(f"cart-arm:twice {a} {b}", run("cart-arm", "--set", a, "--set", b), "--set")
    for problem in PROBLEMS[1:]:
        add(f"{problem}:twice duration", run(problem, "--set", "duration=1", "--set", "duration=2"), "--set")
    add("cart-arm:--duration and --set duration", run("cart-arm", "--duration", "1", "--set", "duration=2"),
        "--set", "--duration")

    # --duration
    for text in ["0", "-1", "-0", "nan", "inf", "-inf", "1e400", "0.001", "0.01", "0.015", "0.0199", "1e-300", "abc",
                 "", "1,5"]:
        add(f"cart-arm:--duration {text!r}", run("cart-arm", "--duration", text), "--duration")
    for problem in PROBLEMS[1:]:
        for text in ["0", "nan", "0.001"]:
            add(f"{problem}:--duration {text!r}", run(problem, "--duration", text), "--duration")

    # the MPC's options
    for option, texts in [("--horizon", ["0", "-1", "-0.0", "nan", "inf", "-inf", "1e400", "abc"]),
                          ("--intervals", ["0", "-1", "2.5", "abc", "nan", "1e3"]),
                          ("--sqp-iterations", ["0", "-1", "2.5", "x"]),
                          ("--deadline", ["0", "-1", "-0.0", "nan", "-inf", "abc"]),
                          ("--mode", ["foo", "", "DEFAULT", "Realtime", " default", "codegen2"]),
                          ("--solver", ["foo", "", "GLPK", "osqp ", "O SQP"])]:
        for text in texts:
            add(f"cart-arm:mpc {option} {text!r}", run("cart-arm", option, text, controller="mpc"), option)
    for text in ["foo", "", "NONE"]:
        add(f"cart-arm:pointwise --solver {text!r}", run("cart-arm", "--solver", text, controller="pointwise"),
            "--solver")
    add("point-mass:mpc --horizon 0", run("point-mass", "--horizon", "0", controller="mpc"), "--horizon")
    add("planar-circle:mpc --intervals 0", run("planar-circle", "--intervals", "0", controller="mpc"), "--intervals")

    # options that do not apply to the controller
    mpc_only = [("--horizon", "0.5"), ("--intervals", "10"), ("--sqp-iterations", "3"), ("--mode", "default"),
                ("--deadline", "0.1")]
    for controller in ("pd", "nominal"):
        for option, value in [*mpc_only, ("--solver", "OSQP")]:
            add(f"cart-arm:{controller} {option}", run("cart-arm", option, value, controller=controller), option)
    for option, value in mpc_only:
        add(f"cart-arm:pointwise {option}", run("cart-arm", option, value, controller="pointwise"), option)

    # unknown problems, controllers, commands and options
    for name in ["foo", "Cart-Arm", "cart_arm", "", "cart-arm ", "../problems/cart_arm", "cart-arm.py",
                 "lexmpc.problems.cart_arm", "point mass"]:
        add(f"unknown problem {name!r}", ("run", name, "--controller", "pd", "--quiet", "--out", "{tmp}/out"),
            "problem")
    for name in ["foo", "PD", "mpc ", "", "lexmpc", "MinNormLaw"]:
        add(f"unknown controller {name!r}", run("cart-arm", controller=name), "--controller")
    add("run without --controller", ("run", "cart-arm", "--out", "{tmp}/out"), "--controller")
    add("run without a problem", ("run", "--controller", "pd"), "problem")
    add("unknown command", ("runn", "cart-arm"), "COMMAND")
    add("no command", (), "COMMAND")
    add("unknown option", run("cart-arm", "--horizn", "1"), "--horizn")
    add("--progress foo", run("cart-arm", "--progress", "foo"), "--progress")
    for name in ["foo", "Cart-Arm", ""]:
        add(f"problems {name!r}", ("problems", name), "problem")

    # --out: under a regular file, onto a regular file, onto a folder that holds files
    for controller in ("pd", "nominal", "pointwise", "mpc"):
        add(f"{controller}:--out under a file", ("run", "cart-arm", "--controller", controller, "--quiet", "--out",
                                                  "{tmp}/file.txt/run"), "--out")
        add(f"{controller}:--out onto a full folder", ("run", "cart-arm", "--controller", controller, "--quiet",
                                                       "--out", "{tmp}/full"), "--out")
    add("--out onto a file", ("run", "cart-arm", "--controller", "pd", "--quiet", "--out", "{tmp}/file.txt"), "--out")
    add("--out two levels under a file", ("run", "point-mass", "--controller", "pd", "--quiet", "--out",
                                          "{tmp}/file.txt/a/b"), "--out")
    add("--out onto a full folder, with --set", ("run", "cart-arm", "--controller", "pd", "--quiet",
                                                            "--out", "{tmp}/full", "--set", "m0=3"), "--out")

    # the other commands
    add("paper --duration 0", ("paper", "--quiet", "--out", "{tmp}/paper", "--duration", "0"), "--duration")
    add("paper --set m0=-1", ("paper", "--quiet", "--out", "{tmp}/paper", "--set", "m0=-1"), "m0")
    add("paper --set foo=1", ("paper", "--quiet", "--out", "{tmp}/paper", "--set", "foo=1"), "foo")
    add("paper twice m0", ("paper", "--quiet", "--out", "{tmp}/paper", "--set", "m0=1", "--set", "m0=2"), "--set")
    add("paper --out under a file", ("paper", "--quiet", "--out", "{tmp}/file.txt/paper"), "--out")
    add("paper --publish under a file", ("paper", "--quiet", "--out", "{tmp}/paper", "--duration", "0.1",
                                         "--publish", "{tmp}/file.txt/docs"), "--publish")
    for extra, field in [(("--modes", "foo"), "--modes"), (("--modes", "realtime,Foo"), "--modes"),
                         (("--modes", ","), "--modes"), (("--duration", "0"), "--duration"),
                         (("--duration", "-1"), "--duration"), (("--duration", "nan"), "--duration"),
                         (("--duration", "abc"), "--duration"), (("--every", "x"), "--every"),
                         (("--growth-duration", "-1", "--modes", "realtime"), "--growth-duration"),
                         (("--every", "0", "--no-growth", "--modes", "converged"), "--every"),
                         (("--out", "{tmp}/file.txt/bench.json", "--modes", "realtime", "--no-reference",
                           "--no-growth"), "--out")]:
        add(f"bench {' '.join(extra)}", ("bench", "--out", "{tmp}/bench.json", *extra), field)
    return cases


CORPUS = build_corpus()

# ----- the check ---------------------------------------------------------------------------------

_ERROR = re.compile(r"^lexmpc: error: (.*)$", re.MULTILINE)


def field_of(stderr: str) -> str | None:
    """FIELD of the last ``lexmpc: error: FIELD: message`` line (None without one)."""
    lines = _ERROR.findall(stderr)
    if not lines or ": " not in lines[-1]:
        return None
    return lines[-1].split(": ", 1)[0]


def names_field(field: str | None, expected: tuple[str, ...]) -> bool:
    """``field`` is one of ``expected``: the same name (with or without the option's dashes), or
    NAME.part, or one of a comma-separated list of fields."""
    if field is None:
        return False
    names = {field, *(f.strip() for f in field.split(","))}
    return any(f == e or f.startswith(e + ".") or (e.startswith("--") and f == e[2:])
               for f in names for e in expected)


@pytest.fixture
def no_run(monkeypatch):
    """The simulator and every solver replaced by recorders that raise AssertionError."""
    calls: list[str] = []

    def forbid(name):
        def called(*args, **kwargs):
            calls.append(name)
            raise AssertionError(f"{name} was called: the input was not refused before running")
        return called

    import cvxpy
    monkeypatch.setattr(lexmpc.simulation, "simulate", forbid("lexmpc.simulation.simulate"))
    monkeypatch.setattr(lexmpc.problem.problem, "simulate", forbid("lexmpc.problem.problem.simulate"))
    monkeypatch.setattr(lexmpc.qp.solver.QPSolver, "solve", forbid("QPSolver.solve"))
    monkeypatch.setattr(cvxpy.Problem, "solve", forbid("cvxpy.Problem.solve"))
    return calls


def test_corpus_size():
    ids = [c.id for c in CORPUS]
    assert len(set(ids)) == len(ids), "case ids must be distinct"
    assert len({c.argv for c in CORPUS}) == len(CORPUS), "command lines must be distinct"
    assert len(CORPUS) >= MIN_CORPUS


def test_specs_cover_every_key():
    """The table of SPECS names exactly the keys of each problem (a new key must get its bad values)."""
    found = plugins()
    for problem in PROBLEMS:
        assert set(SPECS[problem]) == set(found[problem].parameter_defaults()), problem


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id) for c in CORPUS])
def test_malformed_command_line_is_refused(case, tmp_path, monkeypatch, capsys, no_run):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file.txt").write_text("a regular file\n")
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("a file of an earlier run\n")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in case.argv]
    try:
        status = lexmpc.cli.main(argv)
        by_argparse = False
    except SystemExit as exc:                       # argparse's own refusal
        status, by_argparse = exc.code, True
    out, err = capsys.readouterr()
    assert no_run == [], f"ran before refusing: {no_run}"
    assert "Traceback" not in err and "Traceback" not in out
    assert status == 2, f"exit status {status!r}; stderr: {err[-500:]}"
    if by_argparse:
        assert any(f in err for f in case.fields), f"argparse's message does not name {case.fields}: {err[-500:]}"
    else:
        field = field_of(err)
        assert names_field(field, case.fields), f"field {field!r}, expected one of {case.fields}; stderr: {err[-500:]}"
    assert (tmp_path / "full" / "keep.txt").is_file()
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
