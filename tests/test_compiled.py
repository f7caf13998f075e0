"""Compiled model numerics (lexmpc/model/compiled.py, lexmpc/controllers/symbolic_law.py,
lexmpc/controllers/mpc/compiled_horizon.py): the same numbers as the numpy path, strict priority on
the compiled stack, the numpy path kept where nothing can be compiled, the virtual machine without a
compiler, and the on-disk cache."""
import logging

import numpy as np
import pytest
from helpers import level_data, log_uniform_offsets, random_states, singular_states, task_accelerations

casadi = pytest.importorskip("casadi")

from lexmpc.controllers.mpc import LexMPC  # noqa: E402
from lexmpc.controllers.mpc.compiled_horizon import CompiledHorizon, build_compiled_horizon  # noqa: E402
from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout, rollout, task_eta_jacobian  # noqa: E402
from lexmpc.controllers.nominal import MinNormLaw  # noqa: E402
from lexmpc.controllers.rows import ClfRowsAt, first_step_rows  # noqa: E402
from lexmpc.controllers.symbolic_law import (  # noqa: E402
    compilable,
    kappa_expr,
    model_terms,
    output_terms,
    reference_size,
    stack_references,
    stack_solve_expr,
    structural_zeros,
)
from lexmpc.exceptions import SpecError  # noqa: E402
from lexmpc.model import compiled as compiled_module  # noqa: E402
from lexmpc.model.discretization import rk4_zoh_jacobians  # noqa: E402
from lexmpc.problem import load_problem  # noqa: E402
from lexmpc.problems.point_mass import PointMass  # noqa: E402
from lexmpc.simulation import simulate as lm_simulate  # noqa: E402
from lexmpc.tasks.references import Trajectory  # noqa: E402
from lexmpc.tasks.taskspace import TaskSpace  # noqa: E402


@pytest.fixture(scope="module")
def case():
    return load_problem("cart-arm")


@pytest.fixture(scope="module")
def horizon(case):
    ch, why = build_compiled_horizon(case.system, case.hierarchy, 25, 0.02, 1)
    assert ch is not None, why
    return ch


def _kappa_function(case):
    ca = casadi
    x = ca.SX.sym("x", case.system.nx)
    r = ca.SX.sym("r", reference_size(case.hierarchy))
    return ca.Function("kappa", [x, r], list(kappa_expr(case.system, case.hierarchy, x, r)))


def test_compiled_law_equals_numpy_law_on_1000_random_states(case):
    """kappa(x) of the symbolic law against MinNormLaw at 1000 random states and reference times."""
    f = _kappa_function(case)
    law = MinNormLaw(case.system, case.hierarchy)
    refs = case.references()
    rng = np.random.default_rng(0)
    worst, flagged = 0.0, 0
    for _ in range(1000):
        x = np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)])
        sp = refs.at(rng.uniform(0.0, 50.0))
        u, flag = f(x, stack_references(case.hierarchy, sp))
        if float(flag):
            flagged += 1               # near-singular: the compiled path evaluates the numpy law there
            continue
        ref = law.kappa(0.0, x, sp)
        worst = max(worst, float(np.max(np.abs(np.asarray(u).ravel() - ref)) / (1 + np.max(np.abs(ref)))))
    print(f"compiled vs numpy law: worst relative difference {worst:.1e}, {flagged} near-singular states")
    assert worst < 1e-8
    assert flagged < 50


def _stack_function(case):
    ca = casadi
    s, H = case.system, case.hierarchy
    x = ca.SX.sym("x", s.nx)
    M, Minv, drift = model_terms(s, x)
    Js, bs = [], []
    for level in H.levels:
        terms = [output_terms(s, t, x[:s.n], x[s.n:]) for t in level]
        J = ca.vertcat(*[tr[1] for tr in terms])
        Js.append(J)
        bs.append(ca.mtimes(J, drift) + ca.vertcat(*[tr[2] for tr in terms]))
    accels = [ca.SX.sym(f"a{p}", J.shape[0]) for p, J in enumerate(Js)]
    zeros = structural_zeros(s, H)
    return ca.Function("stack", [x, *accels], list(stack_solve_expr(M, Minv, Js, accels, bs, zeros))), \
        [J.shape[0] for J in Js]


@pytest.mark.parametrize("states", ["generic", "singular", "near"])
def test_strict_priority_on_the_compiled_stack(case, states):
    """Lower-level commands do not move higher-level task accelerations (34) on the compiled stack,
    at random states, exactly at the stretched-arm singularity and within 1e-8..1e-2 of it; states the
    compiled stack flags as near-singular are evaluated by the numpy stack (tests/test_stack.py)."""
    f, dims = _stack_function(case)
    rng = np.random.default_rng(1)
    q, dq = {"generic": lambda: random_states(rng, 300), "singular": lambda: singular_states(rng, 100),
             "near": lambda: singular_states(rng, 100, log_uniform_offsets(rng, 100))}[states]()
    worst, evaluated = 0.0, 0
    for qk, dqk in zip(q, dq):
        Minv, bias, Js, jdqs, _ = level_data(case.system, case.hierarchy, qk, dqk)
        x = np.concatenate([qk, dqk])
        accel = [rng.normal(size=d) for d in dims]
        u, flag = f(x, *accel)
        if float(flag):
            continue
        evaluated += 1
        ddy = task_accelerations(Minv, bias, Js, jdqs, np.asarray(u).ravel())
        for p in range(1, len(dims)):
            changed = [a if lv < p else 10 * rng.normal(size=a.shape) for lv, a in enumerate(accel)]
            ddy2 = task_accelerations(Minv, bias, Js, jdqs, np.asarray(f(x, *changed)[0]).ravel())
            scale = max(1.0, max(np.abs(a).max() for a in changed))
            worst = max(worst, max(np.abs(ddy2[i] - ddy[i]).max() for i in range(p)) / scale)
    print(f"{states}: {evaluated} states on the compiled stack, max deviation {worst:.1e}")
    assert worst < 1e-9
    if states == "generic":
        assert evaluated > 290


def test_horizon_functions_equal_numpy(case, horizon):
    s, H = case.system, case.hierarchy
    refs = case.references()
    x0 = np.array([0.1, 0.5, 1.0, 0.2, -0.3, 0.4])
    grid = Grid.build(0.0, 0.02, 25, refs, H.names)
    X, U = nominal_rollout(s, MinNormLaw(s, H).kappa, x0, grid, refs, 1)
    Xc, Uc = horizon.nominal(x0, grid.t, grid.setpoints)
    assert np.abs(Xc - X).max() < 1e-12 and np.abs(Uc - U).max() < 1e-10
    assert np.abs(horizon.rollout(x0, U) - rollout(s, x0, U, 0.02, 1)).max() < 1e-12
    for a, b in zip(horizon.jacobians(X[:-1], U), rk4_zoh_jacobians(s, X[:-1], U, 0.02, 1)):
        assert np.abs(a - b).max() < 1e-12
    for rows, k in ((X[1:], slice(1, None)), (X[-1], -1)):
        e_all, E_all = horizon.etas(rows, grid, k)
        for t in H.tasks:
            e, E = e_all[..., horizon.rows[t.name]], E_all[..., horizon.rows[t.name], :]
            e0, E0 = task_eta_jacobian(s, t, rows, grid.yd[t.name][k], grid.dyd[t.name][k])
            assert np.abs(e - e0).max() < 1e-12 and np.abs(E - E0).max() < 1e-12
    V = horizon.terminal(X[-1], grid)
    V0 = [t.clf.V(task_eta_jacobian(s, t, X[-1], grid.yd[t.name][-1], grid.dyd[t.name][-1])[0]) for t in H.tasks]
    assert np.abs(V - V0).max() < 1e-12


@pytest.mark.parametrize("name", ["cart-arm", "planar-arm", "cart-chain"])
def test_compiled_clf_rows_equal_the_task_spaces_on_1000_random_states(name):
    """L_g V and L_f V + sigma of every task at x(t) (the first-step rows' terms, one compiled call)
    against lexmpc.tasks.TaskSpace at 1000 random states and times, to rounding."""
    problem = load_problem(name)
    s, H = problem.system, problem.hierarchy
    ch, why = build_compiled_horizon(s, H, 10, 0.05, 1)
    assert ch is not None, why
    refs = problem.references()
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(1000):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, s.n), rng.uniform(-3.0, 3.0, s.n)])
        t = float(rng.uniform(0.0, 10.0))
        grid = Grid.build(t, 0.05, 10, refs, H.names)
        got, want = ch.clf_rows(x, grid), ClfRowsAt.of(TaskSpace(s, H, t, x, refs.at(t)))
        for task in H.tasks:
            (g, c), (g0, c0) = got.take([task]), want.take([task])
            scale = 1.0 + np.abs(g0).max() + abs(c0[0])
            worst = max(worst, float(np.abs(g - g0).max() + np.abs(c - c0).max()) / scale)
    print(f"{name}: compiled CLF rows against the task space, worst {worst:.1e}")
    assert worst < 1e-12


def test_the_compiled_level_sqp_takes_its_first_step_rows_from_the_compiled_horizon(case):
    """A step of the compiled level SQP computes no numpy task space, with joint limits too (their
    barrier rows from the compiled M^-1, equal to numpy's); the Python loop, when asked for, keeps it,
    so that its closed loops stay as they were; the rows hold either way."""
    import lexmpc.controllers.mpc.controller as ctl
    made = []

    class Counted(ctl.TaskSpace):
        def __init__(self, *args, **kwargs):
            made.append(1)
            super().__init__(*args, **kwargs)

    refs = case.references()
    x = np.concatenate([case.scenario.q0, case.scenario.dq0])
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ctl, "TaskSpace", Counted)
        mpc = LexMPC(case.system, case.hierarchy, mode="realtime")
        res = mpc.step(0.0, x, refs)
        assert mpc.level_sqp == "c" and not made
        LexMPC(case.system, case.hierarchy, mode="realtime", compiled_sqp=False).step(0.0, x, refs)
        assert len(made) == 1
        limits = load_problem("cart-arm", {"q_max": [np.inf, 2.5, np.inf]}).barriers
        limited = LexMPC(case.system, case.hierarchy, mode="realtime", barriers=limits)
        limited.step(0.0, x, refs)
        assert limited.barriers is not None and limited.level_sqp == "c" and len(made) == 1
    ts = TaskSpace(case.system, case.hierarchy, 0.0, x, refs.at(0.0))
    rows = first_step_rows(ts, case.hierarchy, 1, None)
    assert rows.hard_residual(res.u) <= 1e-9 * (1.0 + np.abs(rows.hh).max())
    assert limited.compiled is not None
    compiled = first_step_rows(limited.compiled.clf_rows(x, limited._grid(0.0, refs), limits), case.hierarchy, 1,
                               None, limits)
    numpy_rows = first_step_rows(ts, case.hierarchy, 1, None, limits)
    np.testing.assert_allclose(compiled.Gh, numpy_rows.Gh, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(compiled.hh, numpy_rows.hh, rtol=1e-12, atol=1e-12)


def test_a_reference_that_is_not_finite_at_t_is_named_on_the_compiled_rows(case, horizon):
    s, H = case.system, case.hierarchy
    bad = case.references()
    name = H.tasks[1].name
    bad.schedules[name] = Trajectory(lambda t: np.zeros(H.tasks[1].dim), H.tasks[1].dim,
                                     ddfn=lambda t: np.full(H.tasks[1].dim, np.nan))
    bad.unchecked = (name,)
    grid = Grid.build(0.0, 0.02, 25, bad, H.names)
    with pytest.raises(SpecError, match=f"setpoints.{name}"):
        horizon.clf_rows(np.zeros(s.nx), grid)


def test_the_compiled_shifted_warm_start_is_the_rollout_of_its_inputs(case, horizon):
    """shifted(x0, u_1..u_{N-1}): the inputs with kappa(x_{N-1}) appended and their rollout, bit for
    bit the compiled rollout's and the compiled law's."""
    s, H = case.system, case.hierarchy
    refs = case.references()
    grid = Grid.build(0.3, 0.02, 25, refs, H.names)
    x0 = np.array([0.1, 0.5, 1.0, 0.2, -0.3, 0.4])
    _, U_prev = nominal_rollout(s, MinNormLaw(s, H).kappa, x0, grid, refs, 1)
    out = horizon.shifted(x0, U_prev[1:], grid)
    assert out is not None
    U, X = out
    assert np.array_equal(U[:-1], U_prev[1:]) and np.array_equal(X, horizon.rollout(x0, U))
    assert np.array_equal(U[-1], horizon.kappa(grid.t[-2], X[-2], grid.setpoint(-2)))


def test_near_singular_stages_continue_on_numpy(case, horizon):
    """A nominal rollout through the stretched arm: the flagged stages are numpy's, the plan is numpy's."""
    s, H = case.system, case.hierarchy
    refs = case.references()
    x0 = np.array([0.0, 0.4, 0.4, 0.0, 0.0, 0.0])            # theta1 = theta2: exactly singular
    grid = Grid.build(0.0, 0.02, 25, refs, H.names)
    before = horizon.numpy_law_evaluations
    Xc, Uc = horizon.nominal(x0, grid.t, grid.setpoints)
    X, U = nominal_rollout(s, MinNormLaw(s, H).kappa, x0, grid, refs, 1)
    assert horizon.numpy_law_evaluations > before
    assert np.abs(Uc - U).max() < 1e-9
    # the MPC's call: the references from the grid, its per-stage set-points made only for the numpy stages
    fresh = Grid.build(0.0, 0.02, 25, refs, H.names)
    Xg, Ug = horizon.nominal(x0, fresh.t, None, fresh)
    assert np.array_equal(Xg, Xc) and np.array_equal(Ug, Uc)


@pytest.mark.slow
def test_compiled_and_numpy_mpc_agree_over_a_closed_loop(case):
    """The MPC (converged mode) on the compiled path and on numpy: the same inputs along 2 s."""
    logs = {}
    for compiled in (False, True):
        mpc = LexMPC(case.system, case.hierarchy, mode="converged", compiled=compiled, condensed=False)
        assert mpc.numerics == ("numpy" if not compiled else "c" if compiled_module.compiler() else "vm")
        logs[compiled] = case.simulate(mpc, duration=2.0, progress=False)
    diff = np.abs(np.asarray(logs[True].u) - np.asarray(logs[False].u)).max()
    print(f"compiled vs numpy closed loop: {diff:.1e}")
    assert diff < 1e-6


class OpaqueMass(PointMass):
    """A point mass whose M(q) goes through np.linalg (as a C++ library would): no symbolic form."""

    def mass_matrix(self, q):
        return np.linalg.inv(np.linalg.inv(super().mass_matrix(q)))


@pytest.mark.parametrize("name", ["point-mass", "planar-arm", "cart-chain"])
def test_teaching_systems_compile_from_their_own_equations(name):
    """The plugins' numpy equations run on symbols: no twin written, the same numbers."""
    problem = load_problem(name)
    assert compilable(problem.system, problem.hierarchy) == ""
    ch, why = build_compiled_horizon(problem.system, problem.hierarchy, 10, 0.05, 1)
    assert ch is not None and ch.has_nominal, why
    refs = problem.references()
    grid = Grid.build(0.0, 0.05, 10, refs, problem.hierarchy.names)
    start, _ = problem.scenario.validated(problem.system, problem.hierarchy)
    rng = np.random.default_rng(3)
    for _ in range(20):
        x0 = start + rng.uniform(-0.2, 0.2, start.size)
        X, U = nominal_rollout(problem.system, MinNormLaw(problem.system, problem.hierarchy).kappa, x0, grid, refs, 1)
        Xc, Uc = ch.nominal(x0, grid.t, grid.setpoints)
        assert np.abs(Uc - U).max() < 1e-8 * (1 + np.abs(U).max())


def test_a_system_without_a_symbolic_form_keeps_numpy_with_a_notice(caplog):
    problem = load_problem("point-mass")
    system = OpaqueMass()
    assert "do not run on CasADi symbols" in compilable(system, problem.hierarchy)
    with caplog.at_level(logging.INFO, logger="lexmpc"):
        mpc = LexMPC(system, problem.hierarchy, mode="realtime")
    assert mpc.numerics == "numpy" and "symbols" in mpc.numerics_reason
    assert any("numpy" in r.getMessage() for r in caplog.records)
    x0, refs = problem.scenario.validated(system, problem.hierarchy)
    log = lm_simulate(system, mpc, x0, refs, 0.2)
    assert log.fallbacks == 0 and log.controller_info["numerics"] == "numpy"
    with pytest.raises(SpecError, match="compiled"):
        LexMPC(system, problem.hierarchy, compiled=True)


def test_without_a_compiler_the_virtual_machine_runs(case, monkeypatch):
    monkeypatch.setenv("LEXMPC_COMPILE", "0")
    ch = CompiledHorizon(case.system, case.hierarchy, 10, 0.02, 1)
    assert ch.backend == "vm" and ch.reason
    x0 = np.array([0.1, 0.5, 1.0, 0.2, -0.3, 0.4])
    U = np.full((10, 3), 0.3)
    assert np.abs(ch.rollout(x0, U) - rollout(case.system, x0, U, 0.02, 1)).max() < 1e-12


def test_the_library_is_cached_on_disk(case, tmp_path, monkeypatch):
    """A second build of the same configuration loads the cached library: the compiler is not called."""
    if compiled_module.compiler() is None:
        pytest.skip("no C compiler here")
    monkeypatch.setenv("LEXMPC_CACHE", str(tmp_path))
    first = CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    assert first.backend == "c"
    assert len(list((tmp_path / "casadi").glob("*.so"))) == 1

    def no_compiler(*args, **kwargs):
        raise AssertionError("the compiler was called again")
    monkeypatch.setattr(compiled_module.subprocess, "run", no_compiler)
    second = CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    assert second.backend == "c"
    # other constants give another library
    monkeypatch.undo()
    monkeypatch.setenv("LEXMPC_CACHE", str(tmp_path))
    CompiledHorizon(case.system, case.hierarchy, 5, 0.03, 1, nominal=False)
    assert len(list((tmp_path / "casadi").glob("*.so"))) == 2


def test_the_portable_build_uses_avx2_only_where_the_processor_reports_it(monkeypatch):
    monkeypatch.setattr(compiled_module.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(compiled_module, "processor", lambda: "model name : some cpu\nflags : fpu sse2 avx avx2 fma")
    assert compiled_module.portable_flags() == ("-O2", "-mavx2", "-ffp-contract=off", "-fPIC", "-shared")
    monkeypatch.setattr(compiled_module, "processor", lambda: "model name : avx2-less\nflags : fpu sse2 avx")
    assert compiled_module.portable_flags() == compiled_module.CFLAGS
    monkeypatch.setattr(compiled_module.platform, "machine", lambda: "aarch64")
    monkeypatch.setattr(compiled_module, "processor", lambda: "Features : fp asimd avx2")
    assert compiled_module.portable_flags() == compiled_module.CFLAGS


def test_the_avx2_build_rounds_as_the_plain_one_bit_for_bit(case, tmp_path, monkeypatch):
    """No fused multiply-add in the AVX2 build: its rollouts and RK4 Jacobians equal the plain -O2
    build's exactly, so turning it on moves no closed loop."""
    if compiled_module.compiler() is None or not compiled_module.has_avx2():
        pytest.skip("no C compiler or no AVX2 here")
    monkeypatch.setenv("LEXMPC_CACHE", str(tmp_path))
    avx2 = CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    monkeypatch.setattr(compiled_module, "has_avx2", lambda: False)
    plain = CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    assert avx2.backend == plain.backend == "c" and len(list((tmp_path / "casadi").glob("*.so"))) == 2
    rng = np.random.default_rng(3)
    for _ in range(20):
        x0 = rng.uniform(-1.0, 1.0, case.system.nx)
        U = rng.uniform(-5.0, 5.0, (5, case.system.nu))
        X = plain.rollout(x0, U)
        assert np.array_equal(avx2.rollout(x0, U), X)
        for a, b in zip(avx2.jacobians(X[:-1], U), plain.jacobians(X[:-1], U)):
            assert np.array_equal(a, b)


def test_native_and_portable_code_are_cached_apart_and_refused_flags_give_way(case, tmp_path, monkeypatch):
    """LEXMPC_NATIVE=1 builds code for the processor under another key than the portable default,
    and its key holds the processor (another kind of processor builds its own library); native flags
    the compiler refuses give the portable build. Both compute the same numbers to rounding."""
    if compiled_module.compiler() is None:
        pytest.skip("no C compiler here")
    monkeypatch.setenv("LEXMPC_CACHE", str(tmp_path))
    libs = tmp_path / "casadi"
    x0 = np.array([0.1, 0.5, 1.0, 0.2, -0.3, 0.4])
    U = np.full((5, 3), 0.3)
    monkeypatch.delenv("LEXMPC_NATIVE", raising=False)
    portable = CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    monkeypatch.setenv("LEXMPC_NATIVE", "1")
    native = CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    assert native.backend == portable.backend == "c" and len(list(libs.glob("*.so"))) == 2
    assert np.abs(native.rollout(x0, U) - portable.rollout(x0, U)).max() < 1e-12
    monkeypatch.setattr(compiled_module, "processor", lambda: "another processor")
    CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    assert len(list(libs.glob("*.so"))) == 3
    monkeypatch.setattr(compiled_module, "NATIVE_CFLAGS", ("-O3", "-mno-such-flag-anywhere", "-fPIC", "-shared"))
    refused = CompiledHorizon(case.system, case.hierarchy, 5, 0.02, 1, nominal=False)
    assert refused.backend == "c" and len(list(libs.glob("*.so"))) == 4
    assert np.abs(refused.rollout(x0, U) - portable.rollout(x0, U)).max() < 1e-12



def test_the_summary_says_where_the_nominal_rollout_runs():
    """A hierarchy the compiled stack does not take keeps the numpy law in the rollout, and says so."""
    from lexmpc import load_problem
    compiled = load_problem("cart-arm").controller("mpc", mode="realtime")
    if compiled.numerics == "numpy":
        pytest.skip("no CasADi: nothing is compiled")
    assert compiled.info()["nominal_numerics"] == compiled.numerics and compiled.info()["nominal_reason"] == ""
    from lexmpc import Coordinate, Hierarchy, Posture, Task
    arm = load_problem("planar-arm").system                 # 3 links: a 3-D level 2 with 2 directions left
    spec = Hierarchy([[Task("first", Coordinate(arm, 0))], [Task("posture", Posture(arm))]])
    partly = LexMPC(arm, spec, mode="realtime")
    info = partly.info()
    assert info["numerics"] == partly.numerics != "numpy"
    assert info["nominal_numerics"] == "numpy" and "left by the levels above" in info["nominal_reason"]


def test_with_joint_limits_the_compiled_law_feeds_the_safety_filter_as_numpy_does():
    """The point mass driven towards a position limit: the nominal rollouts filter inputs (the filter
    acts), and the MPC on the compiled path (law, M^-1 and drift compiled; the filter in numpy) gives
    the numpy MPC's inputs stepped on the same states."""
    from lexmpc.limits.safety_filter import FilterOutcome
    problem = load_problem("point-mass", {"q_max": [0.5, np.inf], "q0": [0.3, 0.0], "dq0": [0.5, 0.0]})
    s, H = problem.system, problem.hierarchy
    a = LexMPC(s, H, mode="realtime", compiled=False, barriers=problem.barriers)
    b = LexMPC(s, H, mode="realtime", barriers=problem.barriers)
    assert b.compiled is not None and b.compiled.has_law and b.compiled.has_step and not b.compiled.has_nominal
    assert b.nominal_numerics == b.numerics != "numpy"
    x, refs = problem.scenario.validated(s, H)
    for k in range(15):
        ua, ub = a.step(0.02 * k, x, refs).u, b.step(0.02 * k, x, refs).u
        assert np.abs(ua - ub).max() < 1e-8 * (1 + np.abs(ua).max())
        x = x + 0.02 * np.concatenate([x[s.n:], s.forward_dynamics(x[:s.n], x[s.n:], ua)])
    acted = b.warm_law.filter.counts[FilterOutcome.FILTERED]
    assert acted > 0 and acted == a.warm_law.filter.counts[FilterOutcome.FILTERED]
