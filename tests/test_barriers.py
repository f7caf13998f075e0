"""Joint limits as barrier rows above every task (pointwise CLF-QP): they hold in closed loops whose
set-points lie beyond them, and a conflict with a task is reported and handled by the safety filter."""
import numpy as np
import pytest

from lexmpc.barriers import JointLimits
from lexmpc.controllers import make_controller
from lexmpc.errors import SpecError
from lexmpc.problem import load_problem
from lexmpc.simulate import simulate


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
