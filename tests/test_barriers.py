"""Joint limits as barrier rows above every task (pointwise CLF-QP, MPC, and the safety filter of the
PD and nominal laws): they hold in closed loops whose set-points lie beyond them, and a conflict with
a task is reported and handled by the safety filter."""
import numpy as np
import pytest

from lexmpc.barriers import BarrierFilter, JointLimits
from lexmpc.controllers import make_controller
from lexmpc.errors import SpecError
from lexmpc.mpc import LexMPC
from lexmpc.problem import load_problem
from lexmpc.simulate import simulate
from lexmpc.taskspace import TaskSpace

# a short horizon keeps the MPC's closed loops quick (as in tests/test_mpc.py)
FAST = dict(horizon=0.2, intervals=10)
# the point mass starts at x = 0.3 moving at 0.5 m/s towards the limit x <= 0.5 (its set-point is x = 1):
# it reaches the limit within the first second. The ECBF (k0 = 25, k1 = 10, double root -5) keeps a
# start with hd + 5 h >= 0, here -0.5 + 5 * 0.199 > 0.
TOWARDS_LIMIT = {"q_max": [0.5, np.inf], "q0": [0.3, 0.0], "dq0": [0.5, 0.0], "duration": 2.0}


def _barrier_residual(problem, log) -> float:
    """The largest (G u - h) / (1 + |h|) of the barrier rows at the applied inputs of a run."""
    _, refs = problem.scenario.validated(problem.system, problem.hierarchy)
    worst = -np.inf
    for t, x, u in zip(log.t, log.x, log.u):
        ts = TaskSpace(problem.system, problem.hierarchy, t, x, refs.at(t), clf_rows=False)
        G, h = problem.barriers.rows(ts)
        worst = max(worst, float(np.max((G @ u - h) / (1.0 + np.abs(h)))))
    return worst


def test_a_position_limit_beyond_the_set_point_holds_and_the_conflict_is_reported():
    """Level 1 wants x = 1, the limit is x <= 0.5: the limit wins, with no violation at all."""
    problem = load_problem("point-mass", {"q_max": [0.5, np.inf]})
    log = simulate(problem, make_controller("pointwise", problem), progress=False)
    assert np.max(log.x[:, 0]) <= 0.5 + 1e-6
    assert np.max(log.x[:, 0]) > 0.45                            # it does go up to the limit
    assert log.fallbacks > 0 and all("filtered by the joint limits" in f for f in log.fallback if f)
    assert abs(log.y["position"][-1, 1] - 1.0) < 0.2               # level 2 still gets y


def test_joint_limits_on_the_case_study():
    """theta1 may not rise above 0.1 rad over its start; the scenario's tasks would take it there."""
    limit = np.pi / 6 + 0.1
    free = load_problem("cart-arm", {"duration": 15.0})
    bounded = load_problem("cart-arm", {"duration": 15.0, "q_max": [np.inf, limit, np.inf]})
    log_free = simulate(free, make_controller("pointwise", free), progress=False)
    log = simulate(bounded, make_controller("pointwise", bounded), progress=False)
    assert np.max(log_free.x[:, 1]) > limit + 0.05                 # without the rows it goes beyond
    assert np.max(log.x[:, 1]) <= limit + 1e-6


def test_a_velocity_limit_holds():
    problem = load_problem("point-mass", {"dq_max": [0.3, 0.3]})
    log = simulate(problem, make_controller("pointwise", problem), progress=False)
    assert np.max(np.abs(log.x[:, 2:])) <= 0.3 + 1e-6


def test_bad_limits_are_rejected():
    with pytest.raises(SpecError):
        JointLimits(2, q_min=[1.0, 0.0], q_max=[0.0, 1.0])
    with pytest.raises(SpecError):
        JointLimits(2, dq_max=[0.0, 1.0])


@pytest.mark.parametrize("law", ["pd", "nominal"])
@pytest.mark.parametrize("limits", [{"q_max": [0.5, np.inf]}, {"dq_max": [0.3, 0.3]}], ids=["position", "velocity"])
def test_the_safety_filter_keeps_the_limits_of_the_pd_and_nominal_laws(law, limits):
    """The laws pull x to 1 (beyond x <= 0.5) or faster than 0.3 m/s; the filtered input keeps the limits,
    and every step the filter changed is reported."""
    problem = load_problem("point-mass", limits)
    controller = make_controller(law, problem)
    log = simulate(problem, controller, progress=False)
    if "q_max" in limits:
        assert np.max(log.x[:, 0]) <= 0.5 + 1e-6 and np.max(log.x[:, 0]) > 0.45
    else:
        assert np.max(np.abs(log.x[:, 2:])) <= 0.3 + 1e-6 and np.max(np.abs(log.x[:, 2:])) > 0.29
    filtered = sum(s == ["filtered"] for s in log.status)
    assert filtered > 0 and filtered == controller.filter.counts["filtered"]
    assert all(i.get("barrier_filter") == "filtered" for s, i in zip(log.status, log.info) if s == ["filtered"])
    assert log.failures == 0 and log.fallbacks == 0
    assert _barrier_residual(problem, log) <= 1e-6


def test_the_filter_gives_the_least_violation_when_the_input_bounds_cannot_keep_the_limits():
    """Braking needs fx <= -9.775 at x = 0.49 moving at 1 m/s; with |fx| <= 2 the filter returns the
    input of U that violates the row least, and says so."""
    problem = load_problem("point-mass", {"q_max": [0.5, np.inf]})
    _, refs = problem.scenario.validated(problem.system, problem.hierarchy)
    x = np.array([0.49, 0.0, 1.0, 0.0])
    ts = TaskSpace(problem.system, problem.hierarchy, 0.0, x, refs.at(0.0), clf_rows=False)
    free = BarrierFilter(problem.barriers, 2, np.full(2, -np.inf), np.full(2, np.inf))
    u, note = free(ts, np.array([5.0, 1.0]))
    assert note == "filtered" and np.allclose(u, [-9.775, 1.0], atol=1e-6)
    u, note = free(ts, np.array([-20.0, 1.0]))
    assert note is None and np.array_equal(u, [-20.0, 1.0])           # already safe: untouched
    bounded = BarrierFilter(problem.barriers, 2, np.full(2, -2.0), np.full(2, 2.0))
    u, note = bounded(ts, np.array([5.0, 1.0]))
    assert note == "least_violation" and np.allclose(u, [-2.0, 1.0], atol=1e-6)
    assert bounded.counts["least_violation"] == 1


@pytest.mark.parametrize("mode", ["default", "realtime"])
def test_mpc_keeps_a_position_limit_beyond_the_set_point_and_reports_the_conflict(mode):
    problem = load_problem("point-mass", TOWARDS_LIMIT)
    log = simulate(problem, make_controller("mpc", problem, mode=mode, **FAST), progress=False)
    assert np.max(log.x[:, 0]) <= 0.5 + 1e-6
    assert np.max(log.x[:, 0]) > 0.49                             # it does go up to the limit
    # the first-step barrier rows hold at every applied input, solved or fallback
    assert _barrier_residual(problem, log) <= 1e-6
    # at the limit level 1 (x -> 1) conflicts with it: reported, not raised, and the limits win
    conflicts = [k for k, s in enumerate(log.status) if s == ["barrier_conflict"]]
    assert conflicts and log.failures >= len(conflicts)
    assert all(log.info[k].get("barrier_conflict") for k in conflicts)
    assert all("conflicts with the joint limits" in log.fallback[k] for k in conflicts)
    # before the conflicts the levels are solved, with the barrier rows among their hard rows
    solved = [i for i in log.info if not i.get("barrier_conflict")]
    assert solved and all(lv["hard_residual"] <= 1e-6 for i in solved for lv in i["levels"])


def test_mpc_keeps_a_velocity_limit():
    problem = load_problem("point-mass", {"dq_max": [0.3, 0.3], "duration": 1.5})
    mpc = make_controller("mpc", problem, **FAST)
    assert mpc.levels[0][2].bl is not None and mpc.levels[0][2].is_dpp()
    log = simulate(problem, mpc, progress=False)
    assert np.max(np.abs(log.x[:, 2:])) <= 0.3 + 1e-6 and np.max(np.abs(log.x[:, 2:])) > 0.29
    assert _barrier_residual(problem, log) <= 1e-6


def test_mpc_without_limits_is_unchanged():
    """No limits (None, or a JointLimits with none finite) build nothing: the inputs are bit-identical."""
    problem = load_problem("point-mass", {"duration": 0.3})
    assert problem.barriers is None
    runs = [simulate(problem, c, progress=False).u for c in (
        LexMPC(problem.system, problem.hierarchy, phi=problem.params["phi"], **FAST),
        make_controller("mpc", problem, **FAST),
        make_controller("mpc", problem, barriers=JointLimits(2), **FAST))]
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])
    mpc = make_controller("mpc", problem, barriers=JointLimits(2), **FAST)
    assert mpc.barriers is None and all(qp.bl is None for _, _, qp in mpc.levels)


def test_the_codegen_mode_refuses_limits():
    problem = load_problem("point-mass", {"q_max": [0.5, np.inf]})
    with pytest.raises(SpecError, match="barriers"):
        make_controller("mpc", problem, mode="codegen")
