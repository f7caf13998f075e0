"""Moving references: the circle's Trajectory and its derivatives, and the end effector of the
planar-circle problem tracking it with the feed-forward of dy_d, ddy_d (nominal law) and with the
reference along the horizon (MPC)."""
import numpy as np
import pytest

from lexmpc import References, SpecError, Trajectory, load_problem
from lexmpc.problems.planar_circle import circle


def ee_error(log):
    """e(t_k) = |y_ee - y_d| at every control instant."""
    return np.linalg.norm(log.y["ee"] - log.yd["ee"], axis=1)


def test_the_circle_has_exact_derivatives():
    """dy_d, ddy_d against central differences of y_d; |y_d - c| = r, |dy_d| = r w, |ddy_d| = r w^2."""
    c, r, period = np.array([1.2, 1.2]), 0.4, 4.0
    ref, w, h = circle(c, r, period, phase=0.3), 2 * np.pi / period, 1e-4
    for t in np.linspace(0.0, 2 * period, 17):
        y, dy, ddy = ref(t)
        np.testing.assert_allclose(dy, (ref.value(t + h) - ref.value(t - h)) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(ddy, (ref(t + h)[1] - ref(t - h)[1]) / (2 * h), atol=1e-7)
        np.testing.assert_allclose(ddy, (ref.value(t + h) - 2 * y + ref.value(t - h)) / h**2, atol=1e-5)
        assert np.linalg.norm(y - c) == pytest.approx(r)
        assert np.linalg.norm(dy) == pytest.approx(r * w)
        assert np.linalg.norm(ddy) == pytest.approx(r * w * w)


def test_the_run_starts_on_the_circle_with_its_velocity():
    problem = load_problem("planar-circle", {"centre": [1.0, 1.5], "radius": 0.3, "phase": 1.0})
    sc, ee = problem.scenario, problem.hierarchy.tasks[0].output
    y, dy, _ = sc.setpoints["ee"](0.0)
    np.testing.assert_allclose(y, [1.0 + 0.3 * np.cos(1.0), 1.5 + 0.3 * np.sin(1.0)])
    np.testing.assert_allclose(ee.value(sc.q0), y, atol=1e-10)
    np.testing.assert_allclose(ee.jacobian(sc.q0) @ sc.dq0, dy, atol=1e-10)


def test_the_nominal_law_tracks_the_circle():
    """Measured (defaults, 2 periods): RMS 7.3 mm, max 8.8 mm after the first period; bound 20 mm.
    The error left is the sampling's: u is held over dt while ddy_d turns."""
    problem = load_problem("planar-circle")
    log = problem.simulate(problem.controller("nominal"), progress=False)
    e = ee_error(log)[log.t >= problem.params["period"]]
    assert log.failures == 0 and not log.diverged
    assert e.max() < 0.02


def test_the_feedforward_matters():
    """Without dy_d, ddy_d (the circle seen as a sequence of set-points) the nominal law lags far behind:
    measured max error after the first period 0.67 m with both left out, 0.46 m without ddy_d alone,
    8.8 mm with them."""
    problem = load_problem("planar-circle")
    ref = problem.scenario.setpoints["ee"]
    problem.scenario.setpoints["ee"] = Trajectory(ref.fn, 2, dfn=lambda t: np.zeros(2), ddfn=lambda t: np.zeros(2))
    log = problem.simulate(problem.controller("nominal"), progress=False)
    e = ee_error(log)[log.t >= problem.params["period"]]
    assert e.max() > 0.1


def test_a_short_mpc_run_tracks_the_circle_without_fallback():
    """One second (50 steps) of the realtime MPC from the start on the circle: no level fails, no
    fallback, and the end effector stays within 3 cm (measured max 0.8 cm with the default
    weight.ee = 5000; 2.7 cm with weight.ee = 50)."""
    problem = load_problem("planar-circle", {"duration": 1.0})
    log = problem.simulate(problem.controller("mpc", mode="realtime"), progress=False)
    assert log.failures == 0 and log.fallbacks == 0 and not log.diverged
    assert ee_error(log).max() < 0.03


def test_references_along_a_grid_are_the_references_at_each_time():
    """References.along (one search per schedule, as the MPC's horizon grid uses it) gives the same
    numbers as References.at at every time, bit for bit, for steps, constants and a trajectory; a
    trajectory that fails names its task."""
    times = 0.013 + 0.02 * np.arange(300)                 # across the set-point changes
    for name in ("planar-circle", "cart-arm"):
        refs = load_problem(name).references()
        along = refs.along(times)
        for k, t in enumerate(times):
            for task, (y, dy, ddy) in refs.at(t).items():
                assert np.array_equal(along[task][0][k], y) and np.array_equal(along[task][1][k], dy)
                assert np.array_equal(along[task][2][k], np.ravel(ddy))
    problem = load_problem("planar-circle")
    schedules = dict(problem.references().schedules)
    schedules["ee"] = Trajectory(lambda t: [0.0, 0.0] if t < 1.0 else [0.0], 2)
    with pytest.raises(SpecError, match="setpoints.ee"):
        References(problem.hierarchy, schedules).along(times)
