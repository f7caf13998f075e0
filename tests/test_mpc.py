"""The lexicographic CLF-MPC (Algorithm 1): DPP levels, feasible warm starts, exact first-step rows,
SQP convergence to the reference, fallbacks on injected failures, and a better J than the nominal law."""
import numpy as np
import pytest

from lexmpc import FallbackKind, LexMPC, SpecError, Status, TaskSpace, load_problem
from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout, terminal_values
from lexmpc.controllers.mpc.level import Plan
from lexmpc.controllers.mpc.level_nlp import LevelNLP
from lexmpc.controllers.mpc.sqp import solve_sqp
from lexmpc.controllers.rows import first_step_rows
from lexmpc.qp import QPSolver, SolveOutcome
from lexmpc.qp.settings import REFERENCE_SETTINGS

# a short horizon keeps the closed loops of the tests quick; the physics and rows are the same
FAST = dict(horizon=0.2, intervals=10)
#: the statuses of a usable MPC level solution
SUCCESS = {Status.CONVERGED, Status.MAX_ITER, Status.STALLED, Status.PARTIAL, Status.WARM_START, Status.DEADLINE}


@pytest.fixture(scope="module")
def problem():
    return load_problem("cart-arm")


@pytest.fixture(scope="module")
def states(problem):
    """States along a nominal closed loop, and its references."""
    short = load_problem("cart-arm", {"duration": 2.0})
    log = short.simulate(short.controller("nominal"), progress=False)
    refs = short.references()
    return [(log.t[k], log.x[k]) for k in range(0, len(log.t), 20)], refs


def test_every_level_is_dpp(problem):
    mpc = LexMPC(problem.system, problem.hierarchy, **FAST)
    assert len(mpc.levels) == 2                      # k - 1 problems for k = 3 levels
    for level in mpc.levels:
        assert level.qp.is_dpp()


def test_nominal_rollout_is_feasible_for_level_1(problem, states):
    """The nominal input meets the hard CLF rows of level 1, and its rollout meets the terminal
    bounds with equality: it is a feasible point of (17)."""
    mpc = LexMPC(problem.system, problem.hierarchy, **FAST)
    pts, refs = states
    for t, x in pts:
        grid = Grid.build(t, mpc.h, mpc.N, refs, problem.hierarchy.names)
        X, U = nominal_rollout(problem.system, mpc.nominal.kappa, x, grid, refs, mpc.substeps)
        ts = TaskSpace(problem.system, problem.hierarchy, t, x, refs.at(t))
        rows = first_step_rows(ts, problem.hierarchy, 1, None)
        assert np.all(rows.Gh @ U[0] <= rows.hh + 1e-9 * (1 + np.abs(rows.hh)))
        lp = LevelNLP(problem.system, problem.hierarchy.tasks, problem.hierarchy.tasks, grid, x, 0.1,
                      mpc.substeps, terminal_values(problem.system, problem.hierarchy.tasks, X[-1], grid))
        assert np.all(lp.violation(X) == 0.0)


def test_no_level_needs_its_fallback_from_these_warm_starts(problem, states):
    mpc = LexMPC(problem.system, problem.hierarchy, **FAST)
    pts, refs = states
    for t, x in pts:
        r = mpc.step(t, x, refs)
        assert r.fallback is None and r.failures == 0
        assert all(s in SUCCESS for s in r.status) and len(r.status) == 2
        for lv in r.levels:
            assert min(lv.terminal_margin) >= -1e-6      # terminal bounds met (within the relaxation)


def _row_violations(problem, t, x, refs, u, u1):
    """Largest violation of the first-step CLF rows (level 1's input u1 and the applied input u) and
    of (16) (level 2, applied input)."""
    ts = TaskSpace(problem.system, problem.hierarchy, t, x, refs.at(t))
    u1 = np.array(u1)
    r1 = first_step_rows(ts, problem.hierarchy, 1, None)
    r2 = first_step_rows(ts, problem.hierarchy, 2, u1)
    scale1 = 1 + np.abs(r1.hh)
    return max(np.max((r1.Gh @ u - r1.hh) / scale1), np.max((r1.Gh @ u1 - r1.hh) / scale1),
               np.max((r2.Gh @ u - r2.hh) / (1 + np.abs(r2.hh))))


@pytest.mark.slow
def test_first_step_rows_hold_at_every_step_of_a_closed_loop(problem):
    short = load_problem("cart-arm", {"duration": 1.0})
    mpc = LexMPC(short.system, short.hierarchy, **FAST)
    log = short.simulate(mpc, progress=False)
    refs = short.references()
    assert log.failures == 0
    worst = max(_row_violations(short, log.t[k], log.x[k], refs, log.u[k], log.results[k].levels[0].u0)
                for k in range(len(log.t)))
    assert worst <= 1e-7


def test_sqp_converges_to_the_reference_from_a_perturbed_start(problem, states):
    """Level 1 solved by OSQP-SQP from a perturbed warm start equals the converged CLARABEL reference."""
    pts, refs = states
    t, x = pts[2]
    mpc = LexMPC(problem.system, problem.hierarchy, **FAST)
    grid = Grid.build(t, mpc.h, mpc.N, refs, problem.hierarchy.names)
    X, U = nominal_rollout(problem.system, mpc.nominal.kappa, x, grid, refs, mpc.substeps)
    ts = TaskSpace(problem.system, problem.hierarchy, t, x, refs.at(t))
    rows = first_step_rows(ts, problem.hierarchy, 1, None)
    level = mpc.levels[0]
    lp = LevelNLP(problem.system, level.cost_tasks, problem.hierarchy.tasks, grid, x, 0.1, mpc.substeps,
                  terminal_values(problem.system, problem.hierarchy.tasks, X[-1], grid))

    def slack(u0):
        return level.slack_cost(rows, u0)

    clarabel, osqp = QPSolver("CLARABEL", REFERENCE_SETTINGS["CLARABEL"]), QPSolver("OSQP")
    ref = solve_sqp(level.qp, clarabel, lp, rows, U, slack, 200, 1e-10)
    # an interior-point QP limits the last steps to about 1e-7: the reference may end "stalled" there
    assert ref.status in (Status.CONVERGED, Status.STALLED) and ref.step_norms[-1] < 1e-6
    rng = np.random.default_rng(3)
    start = U + 0.3 * rng.standard_normal(U.shape)
    start[0] = U[0]                                    # keep the first-step rows satisfied
    sol = solve_sqp(level.qp, osqp, lp, rows, start, slack, 100, 1e-9)
    # one level QP, one backend per solver: the second solve really ran OSQP
    assert level.qp.backend(osqp).solver == "OSQP" and level.qp.backend(clarabel).solver == "CLARABEL"
    assert osqp.calls == len(sol.step_norms) and clarabel.calls == len(ref.step_norms)
    assert np.max(np.abs(sol.U - ref.U)) < 1e-5
    assert sol.step_norms[-1] < 1e-6


class FailingSolver(QPSolver):
    """Fails on the chosen call numbers (1-based), as a crashed or iteration-capped solver would."""

    def __init__(self, fail_on, **kw):
        super().__init__("OSQP", **kw)
        self.fail_on = set(fail_on)

    def solve(self, backend):
        if self.calls + 1 in self.fail_on:
            self.calls += 1
            self.failures += 1
            return SolveOutcome(False, "solver_error", 0.0, "injected")
        return super().solve(backend)


def test_injected_solver_failures_trigger_the_documented_fallbacks(problem, states):
    pts, refs = states
    t, x = pts[1]
    mpc = LexMPC(problem.system, problem.hierarchy, **FAST)
    # first QP of level 1 fails: the nominal input is applied
    mpc.solver = FailingSolver({1})
    r = mpc.step(t, x, refs)
    assert r.failures == 1 and r.fallback.kind is FallbackKind.NOMINAL_INPUT
    assert np.allclose(r.u, mpc.nominal.kappa(t, x, refs.at(t)))
    # level 2 fails at its first QP: level 1's input is kept
    mpc.reset()
    ok = LexMPC(problem.system, problem.hierarchy, **FAST).step(t, x, refs)
    n1 = ok.iterations[0]
    mpc.solver = FailingSolver({n1 + 1})
    r = mpc.step(t, x, refs)
    assert r.failures == 1 and r.fallback.kind is FallbackKind.PREVIOUS_LEVEL and r.fallback.level == 2
    assert np.allclose(r.u, ok.levels[0].u0)


@pytest.mark.slow
def test_a_closed_loop_goes_on_through_repeated_failures(problem):
    short = load_problem("cart-arm", {"duration": 0.6})
    mpc = LexMPC(short.system, short.hierarchy, **FAST)
    mpc.solver = FailingSolver(set(range(1, 400, 7)))
    log = short.simulate(mpc, progress=False)
    assert len(log.t) == 30 and not log.diverged
    assert log.fallbacks > 0 and log.failures >= log.fallbacks
    assert np.all(np.isfinite(log.u)) and np.max(np.abs(log.u)) < 100


def test_bad_options_are_rejected_before_solving(problem):
    with pytest.raises(SpecError, match="installed QP solvers: .*OSQP"):
        LexMPC(problem.system, problem.hierarchy, solver="NOSUCH")
    with pytest.raises(SpecError) as e:
        LexMPC(problem.system, problem.hierarchy, intervals=0)
    assert e.value.field == "intervals"
    with pytest.raises(SpecError) as e:
        LexMPC(problem.system, problem.hierarchy, mode="fastest")
    assert e.value.field == "mode"


@pytest.mark.slow
def test_mpc_beats_the_nominal_law_on_a_shortened_case_study():
    short = load_problem("cart-arm", {"duration": 2.0})
    phi = short.params["phi"]
    w = {t.name: t.cost_weight for t in short.hierarchy.tasks}
    J = {}
    for name, ctrl in (("nominal", short.controller("nominal")),
                       ("mpc", LexMPC(short.system, short.hierarchy, horizon=0.5, intervals=10))):
        log = short.simulate(ctrl, progress=False)
        assert log.failures == 0
        J[name] = log.metrics(phi, w)["J"]
    assert J["mpc"] < J["nominal"]


def test_input_bounds_hold_and_an_infeasible_level_falls_back():
    """With |u_j| <= 12 the MPC keeps its inputs inside U; with bounds far below gravity level 1 is
    infeasible at every step: it is reported, the nominal (clipped) input is used, nothing crashes."""
    for u_max, expect_fallback in ((12.0, False), (0.01, True)):
        short = load_problem("cart-arm", {"duration": 0.1, "u_max": u_max})
        mpc = LexMPC(short.system, short.hierarchy, **FAST)
        log = short.simulate(mpc, progress=False)
        assert len(log.t) == 5 and np.all(np.abs(log.u) <= u_max + 1e-7)
        if expect_fallback:
            # level 1 failed: its QP failed, and the nominal input was used
            assert log.fallbacks == 5 and all(
                r.fallback.kind is FallbackKind.NOMINAL_INPUT and r.fallback.level == 1
                and r.levels[0].status is Status.SOLVER_FAILED for r in log.results)
        else:
            assert log.fallbacks == 0


@pytest.mark.parametrize("compiled", [False, True])
def test_the_costs_kept_for_a_trajectory_are_its_costs(problem, states, compiled):
    """LevelNLP keeps the stage cost and terminal values of the last trajectories it evaluated (the SQP
    evaluates its accepted trial point again): found again only for the same arrays, equal to a fresh
    evaluation, and a batch gives each trajectory's value."""
    pts, refs = states
    t, x = pts[3]
    mpc = LexMPC(problem.system, problem.hierarchy, compiled=compiled, **FAST)
    grid = Grid.build(t, mpc.h, mpc.N, refs, problem.hierarchy.names)
    X, U = nominal_rollout(problem.system, mpc.nominal.kappa, x, grid, refs, mpc.substeps)
    level = mpc.levels[0]
    nlp = level.nlp(grid, x, Plan(U, X))
    cost, V = nlp.stage_cost(X, U), nlp.terminal_values(X)
    assert nlp.stage_cost(X, U) == cost and np.array_equal(nlp.terminal_values(X), V)
    V[:] = -1.0                                          # the caller's copy: what is kept is not touched
    assert np.all(nlp.terminal_values(X) >= 0.0)
    U2 = U + 0.1
    X2 = nlp.rollout(U2)
    fresh = level.nlp(grid, x, Plan(U, X))
    assert nlp.stage_cost(X2, U2) == fresh.stage_cost(X2, U2) != cost
    assert np.array_equal(nlp.terminal_values(X2), fresh.terminal_values(X2))
    X3, U3 = X2.copy(), U2.copy()                         # equal arrays, other objects: evaluated again
    assert nlp.stage_cost(X3, U3) == nlp.stage_cost(X2, U2)
    batch = nlp.stage_cost(np.stack([X, X2]), np.stack([U, U2]))
    assert np.allclose(batch, [cost, nlp.stage_cost(X2, U2)], rtol=1e-14, atol=0)
