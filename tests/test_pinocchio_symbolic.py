"""Robots from URDF on CasADi symbols (lexmpc/model/pinocchio_symbolic.py): the RNEA, M, the bias,
frame placements and the SO(3) logarithm against Pinocchio on random states; the compiled nominal law
of the Panda (3-dimensional levels) against the numpy law; the compiled MPC of the cart-arm's URDF
against its numpy MPC; the Panda's horizon, compiled as called blocks, against its numpy MPC."""
import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="the extra 'pin' is not installed")
ca = pytest.importorskip("casadi")

from lexmpc.controllers.mpc import LexMPC  # noqa: E402
from lexmpc.controllers.nominal import MinNormLaw  # noqa: E402
from lexmpc.controllers.symbolic_law import (  # noqa: E402
    compilable,
    kappa_blocks,
    kappa_expr,
    reference_size,
    stack_references,
    structural_zeros,
)
from lexmpc.model.pinocchio_symbolic import SymbolicRobot, log3  # noqa: E402
from lexmpc.problem import load_problem  # noqa: E402


def _problem(name):
    try:
        return load_problem(name)
    except Exception as exc:            # the Panda's URDF comes with example-robot-data
        pytest.skip(str(exc))


@pytest.mark.parametrize("name", ["cart-arm-urdf", "panda"])
def test_rnea_mass_matrix_bias_and_frames_equal_pinocchio(name):
    problem = _problem(name)
    s = problem.system
    robot = SymbolicRobot(s.model)
    q, dq = ca.SX.sym("q", s.n), ca.SX.sym("dq", s.n)
    fM = ca.Function("M", [q], [robot.mass_matrix(q)])
    fb = ca.Function("b", [q, dq], [robot.bias(q, dq)])
    frame = s.model.nframes - 1
    fR = ca.Function("R", [q], list(robot.frame(q, frame)))
    rng = np.random.default_rng(0)
    worst = {"M": 0.0, "bias": 0.0, "R": 0.0, "p": 0.0}
    for _ in range(200):
        qq, vv = rng.uniform(-np.pi, np.pi, s.n), rng.uniform(-3.0, 3.0, s.n)
        worst["M"] = max(worst["M"], np.abs(np.array(fM(qq)) - s.mass_matrix(qq)).max())
        worst["bias"] = max(worst["bias"], np.abs(np.array(fb(qq, vv)).ravel() - s.bias(qq, vv)).max())
        pin.framesForwardKinematics(s.model, s.data, qq)
        R, p = fR(qq)
        worst["R"] = max(worst["R"], np.abs(np.array(R) - s.data.oMf[frame].rotation).max())
        worst["p"] = max(worst["p"], np.abs(np.array(p).ravel() - s.data.oMf[frame].translation).max())
    print(name, worst)
    assert worst["M"] < 1e-12 and worst["R"] < 1e-12 and worst["p"] < 1e-12
    assert worst["bias"] < 1e-12 * max(1.0, float(np.abs(s.bias(np.ones(s.n), 3 * np.ones(s.n))).max()))


def test_log3_equals_pinocchio_down_to_small_angles():
    R = ca.SX.sym("R", 3, 3)
    f = ca.Function("log3", [R], [log3(R)])
    rng = np.random.default_rng(1)
    for scale in (1e-7, 1e-4, 1e-2, 1.0, 3.0):
        for _ in range(20):
            v = rng.normal(size=3)
            v *= scale / np.linalg.norm(v)
            Rv = pin.exp3(v)
            assert np.abs(np.array(f(Rv)).ravel() - pin.log3(Rv)).max() < 1e-12


def _worst_against_the_numpy_law(problem, f, states, seed):
    """(largest relative difference, states flagged near-singular) of a compiled law f(x, r) -> (u,
    flag) against the numpy law on random states around the start."""
    s, H = problem.system, problem.hierarchy
    law, refs = MinNormLaw(s, H), problem.references()
    x0, _ = problem.scenario.validated(s, H)
    rng = np.random.default_rng(seed)
    worst, flagged = 0.0, 0
    for _ in range(states):
        xs = x0 + rng.uniform(-0.3, 0.3, x0.size)
        sp = refs.at(rng.uniform(0.0, 5.0))
        u, flag = f(xs, stack_references(H, sp))
        if float(flag):
            flagged += 1
            continue
        ref = law.kappa(0.0, xs, sp)
        worst = max(worst, float(np.abs(np.array(u).ravel() - ref).max() / (1 + np.abs(ref).max())))
    return worst, flagged


def test_the_panda_nominal_law_compiles_and_equals_the_numpy_law():
    problem = _problem("panda")
    s, H = problem.system, problem.hierarchy
    assert compilable(s, H) == ""                      # 3-D frame levels, a posture level with one left
    x, r = ca.SX.sym("x", s.nx), ca.SX.sym("r", reference_size(H))
    f = ca.Function("kappa", [x, r], list(kappa_expr(s, H, x, r)))
    worst, flagged = _worst_against_the_numpy_law(problem, f, 200, seed=2)
    print(f"panda law: worst {worst:.1e}, {flagged} flagged")
    assert worst < 1e-8 and flagged < 20


def test_the_blocks_nominal_law_of_the_panda_equals_the_numpy_law():
    """The law as law_terms + stack (lexmpc/controllers/symbolic_law.py, kappa_blocks), M^-1 by LDL^T."""
    problem = _problem("panda")
    f = kappa_blocks(problem.system, problem.hierarchy, structural_zeros(problem.system, problem.hierarchy))
    worst, flagged = _worst_against_the_numpy_law(problem, f, 1000, seed=3)
    print(f"panda blocks law: worst {worst:.1e} relative on {1000 - flagged} states, {flagged} flagged")
    assert worst < 1e-8 and flagged < 100


def test_the_cart_arm_urdf_mpc_compiles_and_equals_numpy_stepped_on_the_same_states():
    problem = _problem("cart-arm-urdf")
    s, H = problem.system, problem.hierarchy
    a = LexMPC(s, H, mode="realtime", compiled=False, intervals=10, horizon=0.2)
    b = LexMPC(s, H, mode="realtime", compiled=True, intervals=10, horizon=0.2)
    assert b.numerics in ("c", "vm")
    x, refs = problem.scenario.validated(s, H)
    for k in range(10):
        ua, ub = a.step(0.02 * k, x, refs).u, b.step(0.02 * k, x, refs).u
        assert np.abs(ua - ub).max() < 1e-8
        x = x + 0.02 * np.concatenate([x[s.n:], s.forward_dynamics(x[:s.n], x[s.n:], ua)])


def test_the_pandas_horizon_compiles_as_blocks_and_equals_numpy_stepped_on_the_same_states():
    problem = _problem("panda")
    s, H = problem.system, problem.hierarchy
    # the default horizon (25 intervals of 20 ms): the library lexmpc bench and lexmpc run build too,
    # compiled once per cache
    a = LexMPC(s, H, mode="realtime", compiled=False)
    b = LexMPC(s, H, mode="realtime")
    assert b.numerics in ("c", "vm") and b.compiled is not None and b.compiled.blocks
    assert b.nominal_numerics == b.numerics
    x, refs = problem.scenario.validated(s, H)
    for k in range(10):
        ua, ub = a.step(0.02 * k, x, refs).u, b.step(0.02 * k, x, refs).u
        assert np.abs(ua - ub).max() < 1e-8 * (1 + np.abs(ua).max())
        x = x + 0.02 * np.concatenate([x[s.n:], s.forward_dynamics(x[:s.n], x[s.n:], ua)])


def test_with_joint_limits_the_compiled_law_is_filtered_and_equals_numpy_stepped_on_the_same_states():
    """The Panda with its URDF's joint limits: the compiled law, M^-1 and drift feed the safety filter
    stage by stage (nominal rollout and warm-start tails); inputs equal the numpy MPC's."""
    problem = _problem("panda")
    s, H = problem.system, problem.hierarchy
    assert problem.barriers is not None
    a = LexMPC(s, H, mode="realtime", compiled=False, barriers=problem.barriers)
    b = LexMPC(s, H, mode="realtime", barriers=problem.barriers)
    assert b.compiled is not None and b.compiled.has_law and not b.compiled.has_nominal
    assert b.nominal_numerics == b.numerics != "numpy" and b.nominal_reason == ""
    x, refs = problem.scenario.validated(s, H)
    for k in range(10):
        ua, ub = a.step(0.02 * k, x, refs).u, b.step(0.02 * k, x, refs).u
        assert np.abs(ua - ub).max() < 1e-8 * (1 + np.abs(ua).max())
        x = x + 0.02 * np.concatenate([x[s.n:], s.forward_dynamics(x[:s.n], x[s.n:], ua)])
