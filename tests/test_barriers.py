"""Joint limits as barrier rows above every task (pointwise CLF-QP, MPC, and the safety filter of the
PD and nominal laws): they hold in closed loops whose set-points lie beyond them, and a conflict with
a task is reported and handled by the safety filter."""
import numpy as np
import pytest

from lexmpc import FallbackKind, JointLimits, LexMPC, SpecError, Status, TaskSpace, load_problem
from lexmpc.limits.safety_filter import FilterOutcome, SafetyFilter

# a short horizon keeps the MPC's closed loops quick (as in tests/test_mpc.py)
FAST = dict(horizon=0.2, intervals=10)
# the point mass starts at x = 0.3 moving at 0.5 m/s towards the limit x <= 0.5 (its set-point is x = 1):
# it reaches the limit within the first second. The ECBF (k0 = 25, k1 = 10, double root -5) keeps a
# start with hd + 5 h >= 0, here -0.5 + 5 * 0.199 > 0.
TOWARDS_LIMIT = {"q_max": [0.5, np.inf], "q0": [0.3, 0.0], "dq0": [0.5, 0.0], "duration": 2.0}


def _barrier_residual(problem, log) -> float:
    """The largest (G u - h) / (1 + |h|) of the barrier rows at the applied inputs of a run."""
    refs = problem.references()
    worst = -np.inf
    for t, x, u in zip(log.t, log.x, log.u):
        ts = TaskSpace(problem.system, problem.hierarchy, t, x, refs.at(t), clf_rows=False)
        G, h = problem.barriers.rows(ts)
        worst = max(worst, float(np.max((G @ u - h) / (1.0 + np.abs(h)))))
    return worst


def test_a_position_limit_beyond_the_set_point_holds_and_the_conflict_is_reported():
    """Level 1 wants x = 1, the limit is x <= 0.5: the limit wins, with no violation at all."""
    problem = load_problem("point-mass", {"q_max": [0.5, np.inf]})
    log = problem.simulate(problem.controller("pointwise"), progress=False)
    assert np.max(log.x[:, 0]) <= 0.5 + 1e-6
    assert np.max(log.x[:, 0]) > 0.45                            # it does go up to the limit
    assert log.fallbacks > 0 and all(f.filtered for f in log.fallback if f is not None)
    assert abs(log.y["position"][-1, 1] - 1.0) < 0.2               # level 2 still gets y


def test_joint_limits_on_the_case_study():
    """theta1 may not rise above 0.1 rad over its start; the scenario's tasks would take it there."""
    limit = np.pi / 6 + 0.1
    paper = {"duration": 15.0, "pointwise_reference": "zero"}       # the paper's u^T u: it overshoots
    free = load_problem("cart-arm", paper)
    bounded = load_problem("cart-arm", {**paper, "q_max": [np.inf, limit, np.inf]})
    log_free = free.simulate(free.controller("pointwise"), progress=False)
    log = bounded.simulate(bounded.controller("pointwise"), progress=False)
    assert np.max(log_free.x[:, 1]) > limit + 0.05                 # without the rows it goes beyond
    assert np.max(log.x[:, 1]) <= limit + 1e-6


def test_a_velocity_limit_holds():
    problem = load_problem("point-mass", {"dq_max": [0.3, 0.3]})
    log = problem.simulate(problem.controller("pointwise"), progress=False)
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
    controller = problem.controller(law)
    log = problem.simulate(controller, progress=False)
    if "q_max" in limits:
        assert np.max(log.x[:, 0]) <= 0.5 + 1e-6 and np.max(log.x[:, 0]) > 0.45
    else:
        assert np.max(np.abs(log.x[:, 2:])) <= 0.3 + 1e-6 and np.max(np.abs(log.x[:, 2:])) > 0.29
    filtered = sum(s == (Status.FILTERED,) for s in log.status)
    assert filtered > 0 and filtered == controller.filter.counts[FilterOutcome.FILTERED]
    # the filter's outcome at every step it changed the input (the step's status) is FILTERED
    assert all(s == (Status.FILTERED,) for s in log.status if Status.FILTERED in s)
    assert log.failures == 0 and log.fallbacks == 0
    assert _barrier_residual(problem, log) <= 1e-6


def test_the_filter_gives_the_least_violation_when_the_input_bounds_cannot_keep_the_limits():
    """Braking needs fx <= -9.775 at x = 0.49 moving at 1 m/s; with |fx| <= 2 the filter returns the
    input of U that violates the row least, and says so."""
    problem = load_problem("point-mass", {"q_max": [0.5, np.inf]})
    refs = problem.references()
    x = np.array([0.49, 0.0, 1.0, 0.0])
    ts = TaskSpace(problem.system, problem.hierarchy, 0.0, x, refs.at(0.0), clf_rows=False)
    G, h = problem.barriers.rows(ts)
    free = SafetyFilter(2, problem.barriers.count, np.full(2, -np.inf), np.full(2, np.inf))
    u, note = free.apply(G, h, np.array([5.0, 1.0]))
    assert note is FilterOutcome.FILTERED and np.allclose(u, [-9.775, 1.0], atol=1e-6)
    u, note = free.apply(G, h, np.array([-20.0, 1.0]))
    assert note is FilterOutcome.PASSED and np.array_equal(u, [-20.0, 1.0])   # already safe: untouched
    bounded = SafetyFilter(2, problem.barriers.count, np.full(2, -2.0), np.full(2, 2.0))
    u, note = bounded.apply(G, h, np.array([5.0, 1.0]))
    assert note is FilterOutcome.LEAST_VIOLATION and np.allclose(u, [-2.0, 1.0], atol=1e-6)
    assert bounded.counts[FilterOutcome.LEAST_VIOLATION] == 1


@pytest.mark.parametrize("mode", ["default", "realtime"])
def test_mpc_keeps_a_position_limit_beyond_the_set_point_and_reports_the_conflict(mode):
    problem = load_problem("point-mass", TOWARDS_LIMIT)
    log = problem.simulate(problem.controller("mpc", mode=mode, **FAST), progress=False)
    assert np.max(log.x[:, 0]) <= 0.5 + 1e-6
    assert np.max(log.x[:, 0]) > 0.49                             # it does go up to the limit
    # the first-step barrier rows hold at every applied input, solved or fallback
    assert _barrier_residual(problem, log) <= 1e-6
    # at the limit level 1 (x -> 1) conflicts with it: reported, not raised, and the limits win
    conflicts = [k for k, s in enumerate(log.status) if s == (Status.BARRIER_CONFLICT,)]
    assert conflicts and log.failures >= len(conflicts)
    assert all(Status.BARRIER_CONFLICT in log.results[k].status for k in conflicts)
    # the conflict's fallback: the nominal input, filtered by the joint limits
    assert all(log.fallback[k].kind is FallbackKind.NOMINAL_INPUT and log.fallback[k].level == 1
               and log.fallback[k].filtered for k in conflicts)
    # before the conflicts the levels are solved, with the barrier rows among their hard rows
    solved = [r for r in log.results if Status.BARRIER_CONFLICT not in r.status]
    assert solved and all(lv.hard_residual <= 1e-6 for r in solved for lv in r.levels)


def test_mpc_keeps_a_velocity_limit():
    problem = load_problem("point-mass", {"dq_max": [0.3, 0.3], "duration": 1.5})
    mpc = problem.controller("mpc", **FAST)
    assert mpc.levels[0].qp.bl is not None and mpc.levels[0].qp.is_dpp()
    log = problem.simulate(mpc, progress=False)
    assert np.max(np.abs(log.x[:, 2:])) <= 0.3 + 1e-6 and np.max(np.abs(log.x[:, 2:])) > 0.29
    assert _barrier_residual(problem, log) <= 1e-6


def test_mpc_without_limits_is_unchanged():
    """No limits (None, or a JointLimits with none finite) build nothing: the inputs are bit-identical."""
    problem = load_problem("point-mass", {"duration": 0.3, "rate_weight": 0.0})
    assert problem.barriers is None
    runs = [problem.simulate(c, progress=False).u for c in (
        LexMPC(problem.system, problem.hierarchy, input_weight=problem.params["phi"], **FAST),
        problem.controller("mpc", **FAST),
        problem.controller("mpc", barriers=JointLimits(2), **FAST))]
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])
    mpc = problem.controller("mpc", barriers=JointLimits(2), **FAST)
    assert mpc.barriers is None and all(level.qp.bl is None for level in mpc.levels)


def test_the_codegen_mode_takes_limits_in_its_compiled_sqp_and_refuses_them_elsewhere():
    """Its compiled level SQP keeps the limits as the realtime mode's does (the same loop, the same
    inputs); where that SQP does not run (CVXPYgen's solvers named, or the loop asked for in Python),
    the limits are refused naming ``barriers``, before any step."""
    pytest.importorskip("casadi", reason="the compiled SQP needs the optional extra lexmpc[fast]")
    problem = load_problem("point-mass", {"dq_max": [0.3, 0.3], "duration": 0.4})
    codegen = problem.controller("mpc", mode="codegen", **FAST)
    if codegen.level_sqp != "c":
        pytest.skip(f"the compiled SQP is unavailable here: {codegen.level_sqp_reason}")
    realtime = problem.controller("mpc", mode="realtime", **FAST)
    assert realtime.level_sqp == "c"
    a, b = problem.simulate(codegen, progress=False), problem.simulate(realtime, progress=False)
    assert np.array_equal(a.u, b.u) and np.max(np.abs(a.x[:, 2:])) <= 0.3 + 1e-6
    for options in ({"solver": "OSQP"}, {"compiled_sqp": False}):
        with pytest.raises(SpecError, match="barriers"):
            problem.controller("mpc", mode="codegen", **options)


def test_the_barrier_rows_of_many_states_at_once_are_those_of_one_state_at_a_time():
    """:meth:`JointLimits.rows_at` with leading dimensions gives every state's rows bit for bit."""
    rng = np.random.default_rng(3)
    limits = JointLimits(3, q_min=[-1.0, -np.inf, -0.5], q_max=[1.0, 2.0, np.inf], dq_max=[np.inf, 0.7, 1.5])
    K = 20
    q, dq = rng.normal(size=(K, 3)), rng.normal(size=(K, 3))
    Minv, drift = rng.normal(size=(K, 3, 3)), rng.normal(size=(K, 3))
    G, h = limits.rows_at(q, dq, Minv, drift)
    assert G.shape == (K, limits.count, 3) and h.shape == (K, limits.count)
    for k in range(K):
        Gk, hk = limits.rows_at(q[k], dq[k], Minv[k], drift[k])
        assert np.array_equal(G[k], Gk) and np.array_equal(h[k], hk)


def test_the_compiled_filtered_nominal_rollout_is_the_stage_by_stage_loop():
    """With joint limits the nominal rollout is one compiled call up to the first stage the safety
    filter changes, then stage by stage (LexMPC._filtered_nominal): on states far from the velocity
    limits (no stage filtered), near them (the filter changes a stage) and beyond them (the first), it
    gives the plan of the stage-by-stage loop over the filtered law (horizon.nominal_rollout)."""
    pytest.importorskip("casadi", reason="the compiled numerics need the optional extra lexmpc[fast]")
    from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout
    problem = load_problem("point-mass", {"dq_max": [0.3, 0.3], "duration": 0.4})
    mpc = problem.controller("mpc", mode="realtime", **FAST)
    if mpc.compiled is None or not mpc.compiled.has_filtered_nominal:
        pytest.skip("the compiled nominal law is unavailable here")
    refs = problem.references()
    rng = np.random.default_rng(0)
    firsts = []
    for _ in range(60):
        x = np.concatenate([rng.uniform(-1.0, 1.0, 2), rng.uniform(-0.4, 0.4, 2)])
        grid = Grid.build(0.0, mpc.h, mpc.N, refs, mpc.hierarchy.names)
        plan = mpc.nominal_plan(x, grid, refs, None)
        X, U = nominal_rollout(mpc.system, mpc._filtered_kappa, x, grid, refs, mpc.substeps,
                               compiled=mpc.compiled)
        assert np.max(np.abs(plan.U - U)) <= 1e-12 and np.max(np.abs(plan.X - X)) <= 1e-12
        terms = mpc.compiled.nominal_terms(x, grid, mpc.u_min, mpc.u_max)
        G, h = mpc.barriers.rows_at(terms[0][:-1, :2], terms[0][:-1, 2:], terms[3], terms[4])
        kept = SafetyFilter.meets_each(G, h, terms[1])
        firsts.append(mpc.N if kept.all() else int(np.argmin(kept)))
    assert mpc.N in firsts and 0 in firsts and any(0 < f < mpc.N for f in firsts)


def test_the_filter_projects_exactly_and_leaves_what_has_no_projection_to_its_slack_qp():
    """Where an input of U meets the rows, the filter's input is the exact projection (DAQP's active
    set; Clarabel at 1e-14 agrees to 1e-10) on every state the nominal law's filter changes along the
    case study with a joint limit, and OSQP's slack QP (``nearest_first=False``) to its tolerance.
    Where no input of U meets them the hard projection gives nothing, and the slack QP the least
    violation."""
    import cvxpy as cp

    from lexmpc.controllers.nominal import MinNormLaw
    from lexmpc.limits.safety_filter import nearest_input
    problem = load_problem("cart-arm", ["q_min=[-inf, pi/6-0.05, -inf]", "rate_weight=0"])
    log = problem.simulate(problem.controller("nominal"), duration=3.0, progress=False)
    refs, law = problem.references(), MinNormLaw(problem.system, problem.hierarchy)
    lo, hi = problem.system.input_bounds()
    exact = SafetyFilter(problem.system.nu, problem.barriers.count, lo, hi)
    slack = SafetyFilter(problem.system.nu, problem.barriers.count, lo, hi, nearest_first=False)
    checked = 0
    for t, x in zip(log.t, log.x):
        u = law.kappa(t, x, refs.at(t))
        G, h = problem.barriers.rows(TaskSpace(problem.system, problem.hierarchy, t, x, refs.at(t), clf_rows=False))
        if SafetyFilter.meets(G, h, u):
            continue
        v, norm = cp.Variable(u.size), np.linalg.norm(G, axis=1)        # Clarabel on unit normals
        cp.Problem(cp.Minimize(cp.sum_squares(v - u)), [G / norm[:, None] @ v <= h / norm, v >= lo, v <= hi]).solve(
            solver="CLARABEL", tol_gap_abs=1e-14, tol_gap_rel=1e-14, tol_feas=1e-14)
        u_exact, outcome = exact.apply(G, h, u)
        assert outcome is FilterOutcome.FILTERED and np.max(np.abs(u_exact - v.value)) <= 1e-10
        assert np.max(np.abs(slack.apply(G, h, u)[0] - v.value)) <= 1e-6
        checked += 1
    assert checked > 20 and exact.nearest_solves == checked
    # braking needs fx <= -9.775 (test above); within |fx| <= 2 no input meets the row
    point = load_problem("point-mass", {"q_max": [0.5, np.inf]})
    x = np.array([0.49, 0.0, 1.0, 0.0])
    G, h = point.barriers.rows(TaskSpace(point.system, point.hierarchy, 0.0, x, point.references().at(0.0),
                                         clf_rows=False))
    assert nearest_input(G / np.linalg.norm(G, axis=1)[:, None], h / np.linalg.norm(G, axis=1),
                         np.array([5.0, 1.0]), np.full(2, -2.0), np.full(2, 2.0)) is None
    boxed = SafetyFilter(2, G.shape[0], np.full(2, -2.0), np.full(2, 2.0))
    u_least, outcome = boxed.apply(G, h, np.array([5.0, 1.0]))
    assert outcome is FilterOutcome.LEAST_VIOLATION and boxed.nearest_solves == 0
    assert u_least[0] == pytest.approx(-2.0, abs=1e-6)        # as hard as the box allows
