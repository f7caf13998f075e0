"""Input rates (lexmpc/controllers/rates.py) and the pointwise CLF-QP's reference input: the options
checked, the rate term's cost and the rate bounds exact, rate_weight = 0 the paper's formulation
bit for bit, the levels still DPP with exact first-step rows, the direct path equal to
problem.solve, the rate bounds held at every step (conflicts relaxed and counted), less chattering,
and u_ref = G(q) holding the robot where the paper's u_ref = 0 lets it fall."""

import numpy as np
import pytest

import lexmpc as lm
from lexmpc import LexMPC, PointwiseCLFQP, SpecError, TaskSpace, load_problem
from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout, terminal_values
from lexmpc.controllers.mpc.level_nlp import LevelNLP
from lexmpc.controllers.rates import InputMemory, InputRates, StepRates
from lexmpc.controllers.rows import first_step_rows
from lexmpc.experiments.bench import row_violations
from lexmpc.qp import QPSolver
from lexmpc.runs import summarize

FAST = dict(horizon=0.2, intervals=10)
U_MIN, U_MAX = -np.full(3, 10.0), np.full(3, 10.0)


# ----- the options and their arithmetic ------------------------------------------------------------
def test_no_rate_options_is_the_papers_formulation():
    assert InputRates.build(3) is None and InputRates.build(3, 0.0, np.inf) is None
    r = InputRates.build(3, 0.01, [1.0, np.inf, 2.0])
    assert r.has_cost and r.has_bounds and r.bounded.tolist() == [True, False, True]
    assert r.weight.tolist() == [0.01] * 3


@pytest.mark.parametrize("weight, bound, field", [
    (-1.0, None, "rate_weight"), (np.nan, None, "rate_weight"), (np.inf, None, "rate_weight"),
    ([0.1, 0.1], None, "rate_weight"), ("abc", None, "rate_weight"), (True, None, "rate_weight"),
    (0.0, 0.0, "rate_max"), (0.0, -1.0, "rate_max"), (0.0, [1.0, np.nan, 1.0], "rate_max"),
    (0.0, [1.0] * 4, "rate_max"), (0.0, [[1.0] * 3], "rate_max")])
def test_bad_rate_options_are_refused_naming_the_field(weight, bound, field):
    with pytest.raises(SpecError) as err:
        InputRates.build(3, weight, bound)
    assert err.value.field == field


def test_rate_cost_and_bounds_by_hand():
    rates = InputRates.build(3, [0.01, 0.02, 0.0], [5.0, np.inf, 1.0])
    u_prev, dt, h = np.array([1.0, -2.0, 9.99]), 0.02, 0.05
    s = StepRates(rates, u_prev, dt, h, U_MIN, U_MAX)
    rng = np.random.default_rng(1)
    U = rng.normal(size=(6, 3))
    w = rates.weight
    by_hand = np.sum(w * (U[0] - u_prev) ** 2) / dt + sum(np.sum(w * (U[k + 1] - U[k]) ** 2) for k in range(5)) / h
    assert s.cost(U) == pytest.approx(by_hand, rel=1e-12)
    assert np.allclose(s.cost(np.stack([U, 2 * U])), [s.cost(U), s.cost(2 * U)], rtol=1e-12)
    lo, hi = s.first_box()
    assert np.allclose(lo, [1.0 - 0.1, -10.0, 9.99 - 0.02]) and np.allclose(hi, [1.0 + 0.1, 10.0, 10.0])
    assert np.allclose(s.first_weight(), np.sqrt(w / dt))
    none = StepRates(rates, None, 0.0, h, U_MIN, U_MAX)
    assert np.all(none.first_weight() == 0) and np.allclose(none.first_box()[0], U_MIN)


def test_limit_gives_a_sequence_within_every_rate_bound():
    rates = InputRates.build(3, 0.0, [5.0, 50.0, 1.0])
    rng = np.random.default_rng(2)
    for _ in range(50):
        s = StepRates(rates, rng.uniform(-5, 5, 3), 0.02, 0.02, U_MIN, U_MAX)
        U = s.limit(rng.normal(scale=8.0, size=(10, 3)))
        assert s.meets(U, tol=1e-12)
        assert np.all(U >= U_MIN) and np.all(U <= U_MAX)
    s = StepRates(rates, np.zeros(3), 0.02, 0.02, U_MIN, U_MAX)
    inside = np.cumsum(np.full((4, 3), 0.001), axis=0)
    assert np.array_equal(s.limit(inside), inside)            # a sequence within the bounds is kept


def test_input_memory_forgets_stale_and_reset_inputs():
    m = InputMemory()
    assert m.previous(0.0) == (None, 0.0)
    m.remember(1.0, np.ones(2))
    u, dt = m.previous(1.02)
    assert np.array_equal(u, np.ones(2)) and dt == pytest.approx(0.02)
    assert m.previous(1.0)[0] is None and m.previous(5.0)[0] is None      # same instant; too old
    m.forget()
    assert m.previous(1.02)[0] is None


def test_problem_keys_are_checked_before_anything_runs():
    problem = load_problem("cart-arm", ["rate_weight=[0.01, 0.02, 0]", "rate_max=[100, inf, 50]",
                                        "pointwise_reference=nominal"])
    opts = problem.controller_options("mpc")
    assert opts["rate_weight"] == [0.01, 0.02, 0.0] and opts["rate_max"] == [100.0, np.inf, 50.0]
    assert problem.controller_options("pointwise")["reference"] == "nominal"
    for bad, field in [("rate_weight=[1, 2]", "rate_weight"), ("rate_max=0", "rate_max"),
                       ("pointwise_reference=Zero", "pointwise_reference")]:
        with pytest.raises(SpecError) as err:
            load_problem("cart-arm", [bad])
        assert err.value.field == field
    with pytest.raises(SpecError) as err:
        PointwiseCLFQP(problem.system, problem.hierarchy, reference="up")
    assert err.value.field == "reference"


def test_every_plugin_declares_the_smoothing_keys():
    from lexmpc.problem.discovery import plugins
    for name, plugin in plugins().items():
        keys = plugin.parameter_defaults()
        assert {"rate_weight", "rate_max", "pointwise_reference"} <= set(keys), name


# ----- the MPC ---------------------------------------------------------------------------------------
def test_rate_weight_zero_builds_the_papers_problem_exactly():
    """--set rate_weight=0 (through the plugin, with its rate_max = inf) builds no rate term anywhere
    and gives the closed loop of a LexMPC without rate options bit for bit."""
    problem = load_problem("cart-arm", ["rate_weight=0", "duration=0.3"])
    through_plugin = problem.controller("mpc", **FAST)
    assert through_plugin.rates is None and all(level.qp.rates is None for level in through_plugin.levels)
    logs = [problem.simulate(c, progress=False)
            for c in (through_plugin, LexMPC(problem.system, problem.hierarchy, input_weight=0.1, **FAST))]
    assert np.array_equal(logs[0].u, logs[1].u) and np.array_equal(logs[0].x, logs[1].x)


def test_levels_with_rates_stay_dpp():
    problem = load_problem("cart-arm")
    mpc = LexMPC(problem.system, problem.hierarchy, rate_weight=0.01, rate_max=100.0, **FAST)
    assert all(level.qp.is_dpp() for level in mpc.levels)


def _level_with_rates(problem, mpc, x, refs, offset):
    """Level 1's QP data at x, with the previous input ``offset`` away from the nominal input (the
    rate-limited nominal rollout is then a feasible point)."""
    grid = Grid.build(0.0, mpc.h, mpc.N, refs, problem.hierarchy.names)
    ts = TaskSpace(problem.system, problem.hierarchy, 0.0, x, refs.at(0.0))
    u_prev = mpc.nominal.kappa(0.0, x, refs.at(0.0)) + offset
    rates = StepRates(mpc.rates, u_prev, 0.02, mpc.h, mpc.u_min, mpc.u_max)
    X, U = nominal_rollout(problem.system, mpc.nominal.kappa, x, grid, refs, mpc.substeps, rates)
    level = mpc.levels[0]
    lp = LevelNLP(problem.system, level.cost_tasks, problem.hierarchy.tasks, grid, x, 0.1, mpc.substeps,
                  terminal_values(problem.system, problem.hierarchy.tasks, X[-1], grid), rates=rates)
    mu = np.random.default_rng(0).uniform(0, 5, len(problem.hierarchy.tasks))
    return level.qp, lp.linearize(X, U, mu), first_step_rows(ts, problem.hierarchy, 1, None), rates, U


def test_direct_path_equals_problem_solve_with_rates():
    problem = load_problem("cart-arm")
    refs = problem.references()
    settings = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 50000}
    x = np.array([0.2, 0.4, 1.2, 0.3, -0.5, 0.8])
    solutions = []
    for path in ("cvxpy", "direct"):
        mpc = LexMPC(problem.system, problem.hierarchy, rate_weight=[0.01, 0.02, 0.03], rate_max=40.0,
                     condensed=False, **FAST)                  # the sparse QP: the one with a direct path
        qp, lin, rows, rates, U_warm = _level_with_rates(problem, mpc, x, refs, np.array([0.3, -0.2, 0.1]))
        assert rates.meets(U_warm) and np.all(rows.Gh @ U_warm[0] <= rows.hh + 1e-9)     # a feasible point
        qp.set(lin, rows, rates)
        assert qp.solve(QPSolver("OSQP", settings, path=path)).ok
        solutions.append(qp.solution())
    (Xc, Uc, mu_c), (Xd, Ud, mu_d) = solutions
    assert np.max(np.abs(Uc - Ud)) < 1e-7 and np.max(np.abs(Xc - Xd)) < 1e-7
    assert np.max(np.abs(mu_c - mu_d)) < 1e-5 * max(1.0, np.max(np.abs(mu_c)))
    lo, hi = rates.first_box()
    assert np.all(Uc[0] >= lo - 1e-7) and np.all(Uc[0] <= hi + 1e-7)
    assert np.all(np.abs(np.diff(Uc, axis=0)) <= 40.0 * 0.02 + 1e-7)


@pytest.mark.parametrize("mode, solver", [("default", "CLARABEL"), ("default", "OSQP"), ("realtime", "OSQP")])
def test_rate_bounds_hold_at_every_step_and_the_rows_stay_exact(mode, solver):
    """Binding rate bounds: |u_k - u_k-1| <= rate_max dt + 1e-9 at every step (the first has no previous
    input), fallbacks included; the level-1 CLF rows and the priority rows exact. OSQP's ADMM may reach
    its iteration cap when many rate bounds are active (a counted fallback, clipped to the bounds too);
    CLARABEL does not."""
    problem = load_problem("cart-arm", ["duration=0.6", "rate_weight=0", "rate_max=[60, 60, 60]"])
    mpc = problem.controller("mpc", mode=mode, solver=solver, **FAST)
    log = problem.simulate(mpc, progress=False)
    rate = np.abs(np.diff(log.u, axis=0)) / problem.scenario.dt
    assert np.max(rate - 60.0) <= 1e-9 / problem.scenario.dt
    assert np.max(rate) >= 60.0 - 1e-6, "the bounds are meant to bind in this scenario"
    assert log.rate_conflicts == 0
    if solver == "CLARABEL":
        assert log.fallbacks == 0
    v = row_violations(problem, log)
    assert v["clf_rows"] <= 1e-9 and v["priority_rows"] <= 1e-9


def test_a_rate_bound_that_level_1_cannot_meet_is_a_counted_relaxation():
    """Rate bounds so tight that no input within them meets level 1's CLF rows: every such step is a
    counted conflict (rows relaxed to the least violation), never a failure, and the bounds hold."""
    # without the rate term the first input is far from one that level 1 can keep within the bounds
    problem = load_problem("cart-arm", ["duration=0.3", "rate_max=[2, 2, 2]", "rate_weight=0"])
    mpc = problem.controller("mpc", solver="CLARABEL", **FAST)
    log = problem.simulate(mpc, progress=False)              # the first step has no previous input
    conflicts = log.rate_conflicts
    assert conflicts > 0 and log.fallbacks == 0
    assert np.max(np.abs(np.diff(log.u, axis=0)) - 2.0 * problem.scenario.dt) <= 1e-9
    assert summarize(problem, log)["rate_conflicts"] == conflicts


def test_the_rate_term_cuts_the_chattering_of_the_point_mass():
    """The point mass's level-2 task cannot converge (its x is level 1's), and the paper's MPC drives
    u_y with a slacked CLF row that is nearly singular: u_y chatters. The rate term smooths it.

    Measured on the sparse QP with OSQP (the default mode's QP when the rate term was chosen) and on
    the condensed QP with DAQP (the default since issue 12): DAQP's exact solutions chatter less to
    begin with (total variation over 3 s 1418 against 2337), so the rate term's gain is smaller there."""
    for condensed, ratio in ((False, 0.5), (True, 0.7)):
        tv, J = {}, {}
        for w in (0.0, 0.01):
            problem = load_problem("point-mass", [f"rate_weight={w}", "duration=3"])
            log = problem.simulate(problem.controller("mpc", condensed=condensed, **FAST), progress=False)
            tv[w] = float(np.abs(np.diff(log.u, axis=0)).sum())
            J[w] = summarize(problem, log)["metrics"]["J"]
        assert tv[0.01] < ratio * tv[0.0] and J[0.01] < J[0.0], (condensed, tv, J)


@pytest.mark.slow
def test_converged_and_reference_modes_agree_with_rates():
    """The SQP's merit includes the rate term: from the same state and previous input, the converged
    OSQP mode and the tight CLARABEL reference give the same input."""
    problem = load_problem("cart-arm", ["rate_weight=0.01"])
    refs = problem.references()
    x = np.array([0.1, np.pi / 6 + 0.1, np.pi / 3 - 0.1, 0.2, -0.1, 0.3])
    us = []
    for mode in ("converged", "reference"):
        mpc = problem.controller("mpc", mode=mode, **FAST)
        mpc.set_previous_input(-0.02, np.array([1.0, -2.0, 1.0]))
        us.append(mpc.step(0.0, x, refs).u)
    assert np.max(np.abs(us[0] - us[1])) < 1e-3


# ----- the pointwise CLF-QP ---------------------------------------------------------------------------
@pytest.mark.parametrize("reference", ["zero", "gravity", "nominal"])
def test_at_rest_on_its_set_points_the_pointwise_law_applies_its_reference(reference):
    """At rest on every set-point each CLF row reads 0 <= 0, so the QP's answer is u_ref itself: the
    paper's u_ref = 0 lets the arm fall, G(q) and the nominal input hold it."""
    problem = load_problem("cart-arm")
    q = np.array([0.0, np.pi / 6, np.pi / 3])
    refs = lm.References(problem.hierarchy, {n: problem.hierarchy[n].output.value(q)
                                             for n in problem.hierarchy.names})
    law = PointwiseCLFQP(problem.system, problem.hierarchy, reference=reference, solver="CLARABEL")
    x = np.r_[q, np.zeros(3)]
    u = law.step(0.0, x, refs).u
    expected = {"zero": np.zeros(3), "gravity": problem.system.gravity(q),
                "nominal": law.nominal.step(0.0, x, refs).u}[reference]
    assert np.max(np.abs(u - expected)) < 1e-6
    assert np.max(np.abs(problem.system.gravity(q))) > 1.0               # holding the arm takes torque


def test_pointwise_rate_bounds_hold_and_conflicts_are_counted():
    """The paper's pointwise law under tight rate bounds: conflicts relaxed and counted; the bounds hold
    at every step, the steps whose level failed (a counted fallback, clipped to them) included."""
    problem = load_problem("cart-arm", ["duration=0.4", "pointwise_reference=zero", "rate_max=[1, 1, 1]"])
    law = problem.controller("pointwise", solver="CLARABEL")
    log = problem.simulate(law, progress=False)
    assert np.max(np.abs(np.diff(log.u, axis=0)) - 1.0 * problem.scenario.dt) <= 1e-9
    assert log.rate_conflicts > 0
    assert all(r.levels[0].rate_conflict for r in log.results if r.rate_conflicts)


def test_a_previous_input_given_before_the_first_step_is_used():
    """set_previous_input: a loop that starts from the actuators' present command keeps its first
    step within the rate bounds too (simulate resets the controller, so this is a step by hand)."""
    problem = load_problem("cart-arm", ["rate_max=[2, 2, 2]"])
    refs, x0 = problem.references(), np.r_[problem.scenario.q0, problem.scenario.dq0]
    for name in ("mpc", "pointwise"):
        ctrl = problem.controller(name, solver="CLARABEL")
        ctrl.set_previous_input(-0.02, np.ones(3))
        u = ctrl.step(0.0, x0, refs).u
        assert np.max(np.abs(u - 1.0)) <= 2.0 * 0.02 + 1e-12, name
