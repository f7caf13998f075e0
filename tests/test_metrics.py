"""Closed-loop metrics (rectangle rule at the control instants) against hand-computed values."""
from types import SimpleNamespace

import numpy as np
import pytest

from lexmpc.metrics import compute_metrics, time_to_halve


def test_time_to_halve_hand_computed():
    t = np.arange(10) * 0.5                              # 0, 0.5, ..., 4.5
    err = np.array([1.0, 0.8, 0.5, 0.2,                  # step at 0: halves at t = 1.0 (0.5 <= 0.5)
                    2.0, 1.5, 1.2,                       # step at 2.0: never below 1.0 before 3.5
                    0.0, 0.0, 0.0])                      # step at 3.5: no error to halve
    assert time_to_halve(t, err, [0.0, 2.0, 3.5]) == [1.0, None, None]
    # a step between samples: its window starts at the first sample after it (t = 2.0, err 2.0),
    # the error reaches 0.0 <= 1.0 at t = 3.5, and the time counts from the step: 3.5 - 1.7
    assert time_to_halve(t, err, [0.0, 1.7]) == [1.0, pytest.approx(1.8, abs=1e-12)]


def test_time_to_halve_exact_threshold_and_empty_window():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    err = np.array([4.0, 2.0000001, 2.0, 1.0])
    assert time_to_halve(t, err, [0.0]) == [2.0]
    # [0, 0.5) holds only t = 0; the second window starts at t = 1 (err 2.0000001, half of it is
    # just above 1.0), so the error halves at t = 3: 3 - 0.5
    assert time_to_halve(t, err, [0.0, 0.5]) == [None, 2.5]


def test_time_to_halve_leaves_out_steps_after_the_run():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    err = np.array([4.0, 2.0, 1.0, 0.5])
    assert time_to_halve(t, err, [0.0, 10.0]) == [1.0]
    assert time_to_halve(t, err, [10.0]) == []


def test_time_to_halve_step_without_a_sample_inside_the_run():
    """Two steps within one control period: the first has no sample (None), but the run goes on,
    so the later step still gets its entry (one entry per step inside the run)."""
    t = np.array([0.0, 1.0, 2.0, 3.0])
    err = np.array([4.0, 2.0, 1.0, 0.5])
    assert time_to_halve(t, err, [0.0, 0.5, 0.7]) == [None, None, pytest.approx(1.3)]


def make_log():
    dt = 0.5
    t = np.arange(4) * dt
    u = np.array([[1.0, 0.0], [0.0, 2.0], [-3.0, 0.0], [1.0, 1.0]])          # |u|^2 = 1, 4, 9, 2
    y = {"a": np.array([[1.0], [0.5], [0.25], [0.0]]), "b": np.array([[3.0, 4.0], [0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])}
    yd = {"a": np.zeros((4, 1)), "b": np.zeros((4, 2))}
    eta = {"a": np.array([[1.0, 0.0], [0.5, -1.0], [0.25, 0.0], [0.0, 0.0]]),   # |eta|^2 = 1, 1.25, 0.0625, 0
           "b": np.zeros((4, 4))}
    eta["b"][0] = [3.0, 4.0, 0.0, 0.0]                                         # |eta|^2 = 25, 0, 0, 0
    return SimpleNamespace(dt=dt, t=t, u=u, y=y, yd=yd, eta=eta)


def test_compute_metrics_hand_computed():
    log = make_log()
    m = compute_metrics(log, phi=0.1, weights={"a": 2.0, "b": 10.0}, step_times={"a": [0.0], "b": [0.0, 1.0]})
    effort = 0.5 * (1 + 4 + 9 + 2)                                            # 8
    J = 0.5 * (0.1 * 16 + 2.0 * (1 + 1.25 + 0.0625 + 0) + 10.0 * 25)        # 0.5 * (1.6 + 4.625 + 250)
    assert m["effort"] == pytest.approx(effort, rel=1e-15)
    assert m["J"] == pytest.approx(J, rel=1e-15)
    assert m["iae"]["a"] == pytest.approx(0.5 * (1 + 0.5 + 0.25 + 0), rel=1e-15)
    assert m["iae"]["b"] == pytest.approx(0.5 * (5 + 0 + 1 + 0), rel=1e-15)
    assert m["max_abs_u"] == [3.0, 2.0]
    # |e_a| = 1, 0.5, ...: halves at 0.5; |e_b| = 5, 0 | 1, 0: halves 0.5 after each step
    assert m["time_to_halve"] == {"a": [0.5], "b": [0.5, 0.5]}


def test_time_to_halve_only_for_requested_tasks():
    m = compute_metrics(make_log(), 0.1, {"a": 2.0, "b": 10.0}, {"b": [0.0, 1.5]})
    assert m["time_to_halve"] == {"b": [0.5, None]}      # step at 1.5: |e_b| = 0 there, nothing to halve


def test_metrics_through_log_method():
    from lexmpc import Fallback, FallbackKind, Log, Status, StepResult
    base = make_log()
    results = [StepResult(u=u, status=(Status.OK,)) for u in base.u]
    results[1] = StepResult(u=base.u[1], status=(Status.FAILED,), fallback=Fallback(FallbackKind.GRAVITY), failures=1)
    log = Log(problem="p", controller="c", dt=base.dt, t=base.t, x=np.zeros((4, 2)), u=base.u, y=base.y,
              yd=base.yd, eta=base.eta, V={}, step_time=np.zeros(4), results=results)
    assert log.fallbacks == 1 and log.failures == 1
    m = log.metrics(0.0, {"a": 1.0, "b": 0.0})
    assert m["J"] == pytest.approx(0.5 * (1 + 1.25 + 0.0625), rel=1e-15)
    assert m["time_to_halve"] == {}
