"""Closed loops on the case study (10 s, first set-point step): PD (65) and the nominal min-norm law
(51) drive the cart error (task 1) to half; task 1 follows its designed linear error dynamics."""
import numpy as np
import pytest

from lexmpc import load_problem

WEIGHTS = {"cart": 50.0, "ee": 50.0, "theta1": 50.0}


def run(name):
    problem = load_problem("cart-arm", {"duration": 10.0})
    log = problem.simulate(problem.controller(name), progress=False)
    assert not log.diverged and log.fallbacks == 0 and log.failures == 0
    assert len(log.t) == 500 and np.all(np.isfinite(log.u))
    return problem, log


@pytest.mark.slow
def test_pd_loop_halves_cart_error_and_follows_linear_response():
    problem, log = run("pd")
    m = log.metrics(0.1, WEIGHTS, {"cart": [0.0]})
    t_half = m["time_to_halve"]["cart"][0]
    assert t_half is not None and 0.0 < t_half < 10.0
    # level 1 is feedback-linearized: e'' + Kd e' + Kp e = 0 with e(0) = -0.5, e'(0) = 0
    e = (log.y["cart"] - log.yd["cart"])[:, 0]
    assert e[0] == pytest.approx(-0.5, abs=1e-12)
    s1, s2 = np.roots([1.0, problem.params["kd"], problem.params["kp"]])
    expected = e[0] * (s2 * np.exp(s1 * log.t) - s1 * np.exp(s2 * log.t)) / (s2 - s1)
    assert np.abs(e - expected).max() < 0.01          # zero-order hold at 0.02 s: O(dt) error
    # the analytic time to halve (about 3.5 s) agrees to within a couple of control periods
    t_exact = log.t[np.nonzero(np.abs(expected) <= 0.25)[0][0]]
    assert abs(t_half - t_exact) <= 0.05


@pytest.mark.slow
def test_nominal_loop_halves_cart_error_with_decreasing_clf():
    problem, log = run("nominal")
    m = log.metrics(0.1, WEIGHTS, {"cart": [0.0]})
    t_half = m["time_to_halve"]["cart"][0]
    assert t_half is not None and 0.0 < t_half < 10.0
    V = log.V["cart"]
    assert np.all(np.diff(V) < 0)                      # the level-1 CLF decreases at every step
    # RES-CLF guarantee (43)-(46) for the served level 1: V(t) <= V(0) exp(-(gamma/eps) t); the
    # min-norm law makes it nearly tight at the start (Vdot = -sigma), zero-order hold costs < 1e-3
    c3 = problem.hierarchy["cart"].clf.c3
    ratio = V / (V[0] * np.exp(-c3 * log.t))
    assert ratio.max() <= 1.0 + 1e-3
    assert ratio[1] > 0.999                             # ... and the bound is nearly tight at first
