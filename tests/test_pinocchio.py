"""The Pinocchio plugin: the cart-arm's URDF against the analytic model, analytic derivatives against
finite differences, the task kinds on the Panda, and the SO(3) orientation task."""
import numpy as np
import pytest

pin = pytest.importorskip("pinocchio", reason="the extra 'pin' is not installed (pip install -e '.[pin]')")

from lexmpc import (  # noqa: E402
    CentreOfMass,
    Constant,
    FrameOrientation,
    FramePosition,
    Hierarchy,
    MissingExtraError,
    Posture,
    Problem,
    Scenario,
    SpecError,
    Status,
    Task,
    load_problem,
)
from lexmpc.model import jacobian, rk4_zoh, rk4_zoh_jacobians  # noqa: E402
from lexmpc.problems.cart_arm import CartArm  # noqa: E402
from lexmpc.problems.cart_arm_urdf import T_ABS_TO_URDF as T  # noqa: E402
from lexmpc.problems.cart_arm_urdf import urdf_system  # noqa: E402

TOL = 1e-9


@pytest.fixture(scope="module")
def pair():
    """The analytic cart-arm with non-default parameters, and the same robot from its URDF."""
    arm = CartArm(m0=2.5, m1=1.2, m2=0.8, L1=0.9, L2=1.1, l1=0.4, l2=0.6, I1=0.07, I2=0.09, hc=0.3)
    return arm, urdf_system(arm)


@pytest.fixture(scope="module")
def panda():
    from lexmpc.problems.panda import panda_urdf
    try:
        panda_urdf()
    except MissingExtraError as exc:
        pytest.skip(f"the Panda's URDF is not installed: {exc}")
    return load_problem("panda")


def _states(rng, k=25):
    return rng.uniform(-2.5, 2.5, (k, 3)), rng.uniform(-3, 3, (k, 3))


def test_urdf_cart_arm_matches_analytic_dynamics(pair, rng):
    arm, robot = pair
    q, dq = _states(rng)
    qu, dqu = q @ T.T, dq @ T.T                               # relative angles of the URDF
    assert np.abs(T.T @ robot.mass_matrix(qu) @ T - arm.mass_matrix(q)).max() < TOL
    assert np.abs(robot.bias(qu, dqu) @ T - arm.bias(q, dq)).max() < TOL          # T^T bias_urdf
    assert np.abs(robot.gravity(qu) @ T - arm.gravity(q)).max() < TOL
    # energies agree up to a constant (Pinocchio counts the cart's own potential m0 g hc)
    offset = robot.energy(qu, dqu) - arm.energy(q, dq)
    assert np.abs(offset - arm.m0 * arm.g * arm.hc).max() < TOL
    # the same motion under the same generalized forces: u = T^T u_urdf
    u = rng.normal(size=(25, 3)) * 5
    u_urdf = u @ np.linalg.inv(T)                              # rows: (T^-T u)^T
    ddq = robot.forward_dynamics(qu, dqu, u_urdf) @ np.linalg.inv(T).T
    assert np.abs(ddq - arm.forward_dynamics(q, dq, u)).max() < TOL


def test_urdf_cart_arm_matches_analytic_tasks(pair, rng):
    arm, robot = pair
    q, dq = _states(rng)
    qu, dqu = q @ T.T, dq @ T.T
    pairs = [(arm.end_effector(), FramePosition(robot, "ee", "xz")), (arm.cart_position(), Posture(robot, ["p"])),
             (arm.joint(1), Posture(robot, ["theta1"]))]
    for a, b in pairs:
        assert np.abs(a.value(q) - b.value(qu)).max() < TOL
        assert np.abs(a.jacobian(q) - b.jacobian(qu) @ T).max() < TOL             # J = J_urdf T
        assert np.abs(a.jdot_dq(q, dq) - b.jdot_dq(qu, dqu)).max() < TOL


def test_analytic_rk4_jacobians_match_finite_differences(pair, rng):
    _, robot = pair
    x = np.concatenate(_states(rng, 6), axis=-1)
    u = rng.normal(size=(6, 3))
    x_next, A, B = rk4_zoh_jacobians(robot, x, u, 0.02, 3)
    assert np.abs(x_next - rk4_zoh(robot, x, u, 0.02, 3)).max() < 1e-14
    D = jacobian(lambda z: rk4_zoh(robot, z[..., :6], z[..., 6:], 0.02, 3), np.concatenate([x, u], -1), False)
    assert np.abs(D[..., :6] - A).max() < 1e-8 and np.abs(D[..., 6:] - B).max() < 1e-8


def test_urdf_cart_arm_conserves_energy_like_the_analytic_model(pair):
    """5 s of free motion of both models from the same state: the energy drift (the integrator's) is
    small, and the two trajectories agree."""
    arm, robot = pair
    x = np.array([0.0, 0.7, 0.3, 0.5, 1.0, -1.0])              # absolute angles
    xu = np.concatenate([T @ x[:3], T @ x[3:]])
    e0, e0u = arm.energy(x[:3], x[3:]), robot.energy(xu[:3], xu[3:])
    for _ in range(250):
        x, xu = rk4_zoh(arm, x, np.zeros(3), 0.02, 10), rk4_zoh(robot, xu, np.zeros(3), 0.02, 10)
    assert abs(robot.energy(xu[:3], xu[3:]) - e0u) < 1e-5
    assert abs((robot.energy(xu[:3], xu[3:]) - e0u) - (arm.energy(x[:3], x[3:]) - e0)) < 1e-9
    assert np.abs(np.concatenate([T @ x[:3], T @ x[3:]]) - xu).max() < 1e-9


def _fd_checks(out, q, dq):
    """J against central differences of h, and Jdot dq against the second difference of h along dq."""
    J = out.jacobian(q)
    h = 1e-5
    J_fd = np.stack([(out.value(q + h * e) - out.value(q - h * e)) / (2 * h) for e in np.eye(q.size)], -1)
    s = 1e-4
    jdq_fd = (out.value(q + s * dq) - 2 * out.value(q) + out.value(q - s * dq)) / s**2
    return np.abs(J - J_fd).max(), np.abs(out.jdot_dq(q, dq) - jdq_fd).max()


def test_panda_task_kinds_against_finite_differences(panda, rng):
    robot = panda.system
    # the orientation target is the start pose: errors stay well below pi, where log3 is well conditioned
    pin.framesForwardKinematics(robot.model, robot.data, panda.scenario.q0)
    R0 = robot.data.oMf[robot.frame_id("panda_hand_tcp")].rotation.copy()
    outputs = [FramePosition(robot, "panda_hand_tcp"), FrameOrientation(robot, "panda_hand_tcp", R0),
               CentreOfMass(robot), Posture(robot, ["panda_joint2", "panda_joint4"])]
    for _ in range(5):
        q, dq = panda.scenario.q0 + rng.uniform(-0.5, 0.5, 7), rng.uniform(-1, 1, 7)
        for out in outputs:
            err_J, err_jdq = _fd_checks(out, q, dq)
            assert err_J < 1e-8, out.name
            assert err_jdq < 1e-5, out.name                    # the second difference's own error


def test_orientation_error_is_zero_at_the_target(panda, rng):
    robot = panda.system
    q = panda.scenario.q0 + rng.uniform(-0.5, 0.5, 7)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    R = robot.data.oMf[robot.frame_id("panda_hand_tcp")].rotation.copy()
    out = FrameOrientation(robot, "panda_hand_tcp", R)
    assert np.abs(out.value(q)).max() < 1e-12
    # a rotation of a about a unit axis w gives the error -a w (log3(R_d^T R) with R_d = R exp(a w))
    w = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    far = FrameOrientation(robot, "panda_hand_tcp", R @ pin.exp3(1.0 * w))
    assert np.allclose(far.value(q), -w, atol=1e-12)


def test_orientation_closed_loop_from_one_radian_converges(panda):
    """The hand turned 1 rad away from its target: orientation (level 1) above posture (level 2)."""
    robot = panda.system
    q0 = panda.scenario.q0
    pin.framesForwardKinematics(robot.model, robot.data, q0)
    R0 = robot.data.oMf[robot.frame_id("panda_hand_tcp")].rotation.copy()
    axis = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    orient = Task("orientation", FrameOrientation(robot, "panda_hand_tcp", R0 @ pin.exp3(axis)), clf_epsilon=0.2)
    posture = Task("posture", Posture(robot), clf_epsilon=1.0)
    scenario = Scenario(q0=q0, dq0=np.zeros(7), setpoints={"orientation": Constant(np.zeros(3)),
                                                          "posture": Constant(q0)}, duration=5.0)
    problem = Problem("panda-orientation", robot, Hierarchy([[orient], [posture]]), scenario, panda.params)
    log = problem.simulate(problem.controller("nominal"), progress=False)
    err = np.linalg.norm(log.y["orientation"], axis=1)
    assert abs(err[0] - 1.0) < 1e-12
    assert err[-1] < 1e-2 and log.fallbacks == 0


def test_panda_scenario_is_reachable_and_bounded(panda):
    robot = panda.system
    assert robot.n == 7 and [len(lv) for lv in panda.hierarchy.levels] == [1, 1, 1]
    lo, hi = robot.input_bounds()
    assert np.allclose(hi, [87, 87, 87, 87, 12, 12, 12]) and np.allclose(lo, -hi)
    assert panda.barriers is not None                           # the URDF's joint limits


def test_bad_urdf_input_is_named(pair):
    _, robot = pair
    with pytest.raises(SpecError, match="frame"):
        FramePosition(robot, "no_such_frame")
    with pytest.raises(SpecError, match="axes"):
        FramePosition(robot, "ee", "xw")
    with pytest.raises(SpecError, match="target"):
        FrameOrientation(robot, "ee", np.eye(3) * 2)
    with pytest.raises(SpecError, match="posture.joints"):
        Posture(robot, ["elbow"])


@pytest.mark.slow
def test_panda_mpc_runs_five_seconds_without_level_one_fallback(panda):
    """5 s of the Panda scenario under the MPC (realtime mode, its default QP, the URDF's joint limits as
    barrier rows): no fallback and no limit conflict at level 1, and the hand closes on its target."""
    log = panda.simulate(panda.controller("mpc", mode="realtime"), duration=5.0, progress=False)
    assert not log.diverged and np.all(np.isfinite(log.u))
    assert not [f for f in log.fallback if f is not None and f.level == 1]
    assert not [s for s in log.status if Status.BARRIER_CONFLICT in s]
    e = np.linalg.norm(log.y["position"] - log.yd["position"], axis=1)
    assert e[-1] < 0.6 * e[0]
    q = log.x[:, :7]
    assert np.all(q >= panda.barriers.q_min - 1e-6) and np.all(q <= panda.barriers.q_max + 1e-6)


def test_frame_jacobian_time_variation_matches_finite_differences(panda, rng):
    """The matrix Jdot (Pinocchio's Jacobian time variation) against d/ds J(q + s dq); Jdot dq against
    the classical acceleration; for posture both are zero."""
    robot = panda.system
    pos = FramePosition(robot, "panda_hand_tcp")
    for _ in range(5):
        q, dq = panda.scenario.q0 + rng.uniform(-0.5, 0.5, 7), rng.uniform(-1, 1, 7)
        s = 1e-6
        fd = (pos.jacobian(q + s * dq) - pos.jacobian(q - s * dq)) / (2 * s)
        assert np.abs(pos.jdot(q, dq) - fd).max() < 1e-8
        assert np.abs(pos.jdot(q, dq) @ dq - pos.jdot_dq(q, dq)).max() < 1e-12
    assert not np.any(Posture(robot).jdot(q, dq))


def test_a_missing_extra_is_a_clear_cli_error(monkeypatch, capsys, tmp_path):
    import sys

    from lexmpc.cli import main
    monkeypatch.setitem(sys.modules, "pinocchio", None)       # `import pinocchio` now raises ImportError
    assert main(["run", "cart-arm-urdf", "--controller", "pd", "--duration", "0.1", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "needs pinocchio" in err and "pip install 'lexmpc[pin]'" in err and "-e '.[pin]'" in err
