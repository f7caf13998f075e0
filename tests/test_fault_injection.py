"""Solver faults injected into every controller and MPC mode: exceptions of several types, infeasible
statuses and non-finite solutions, at p = 0.1, 0.5 and 1.0 of the solves. The loop always completes,
the inputs stay finite and inside their bounds, and every failed solve is counted (per level in the
step's reports, in all in summary.json): the injected faults and the solvers' own failures, which
the faulty backends count as they pass them on."""

import cvxpy as cp
import numpy as np
import pytest

import lexmpc as lm
from lexmpc.qp import QPSolver, SolveOutcome
from lexmpc.runs import summarize

EXCEPTIONS = [RuntimeError("injected"), ValueError("injected"), ZeroDivisionError("injected"),
              cp.error.SolverError("injected"), KeyError("injected"), OSError("injected"), MemoryError("injected")]
FAULTS = ["raise", "infeasible", "nan"]


class FaultyBackend:
    """A real backend whose solves, at rate p, raise, report infeasibility, or give a solution (and
    multipliers) that is not finite, as a crashed, iteration-capped or broken solver would."""

    def __init__(self, inner, solver: "FaultySolver"):
        self.inner, self.solver, self.fault = inner, solver, None

    def set(self, param, value):
        self.inner.set(param, value)

    def set_block(self, block, blocks):
        self.inner.set_block(block, blocks)

    def solve(self):
        self.fault = self.solver.draw()
        if self.fault == "raise":
            raise EXCEPTIONS[self.solver.injected % len(EXCEPTIONS)]
        if self.fault == "infeasible":
            return SolveOutcome(False, "primal_infeasible", 0.0, "injected")
        out = self.inner.solve()                  # "nan": a successful solve whose values are NaN
        if not out.ok:
            if self.fault == "nan":               # the solve failed by itself: the fault was not injected
                self.solver.injected -= 1
                self.fault = None
            self.solver.genuine += 1              # the solver's own failure, counted as every failure is
        return out

    def value(self, var):
        v = self.inner.value(var)
        return np.full_like(np.asarray(v, float), np.nan) if self.fault == "nan" else v

    def dual(self, constraint):
        d = self.inner.dual(constraint)
        return None if d is None else (np.full_like(np.asarray(d, float), np.nan) if self.fault == "nan" else d)


class FaultySolver(QPSolver):
    """The controller's own solver (same name, settings, path) whose backends inject faults at rate
    p: every (1/p)-th solve, the kinds of fault and exception taking turns."""

    def __init__(self, base: QPSolver, p: float):
        super().__init__(base.name, base.settings, path=base.path)
        self.period, self.solves, self.injected, self.genuine = round(1 / p), 0, 0, 0

    def draw(self):
        """The fault of the next solve, or None."""
        self.solves += 1
        if self.solves % self.period:
            return None
        self.injected += 1
        return FAULTS[self.injected % len(FAULTS)]

    def make_backend(self, problem, variables, constraints=None, **options):
        return FaultyBackend(super().make_backend(problem, variables, constraints, **options), self)


#: name: (controller, options, seconds): enough solves that p = 0.1 injects some
CASES = {
    "pointwise": ("pointwise", {}, 1.0),
    "pointwise-clarabel": ("pointwise", {"solver": "CLARABEL"}, 1.0),
    "mpc-default": ("mpc", {"horizon": 0.2, "intervals": 10}, 0.3),
    # the Python SQP loop, whose QP solver the faults go into (the compiled loop's: tests/test_native_sqp.py)
    "mpc-realtime": ("mpc", {"mode": "realtime", "compiled_sqp": False}, 0.3),
    "mpc-converged": ("mpc", {"mode": "converged", "horizon": 0.2, "intervals": 10}, 0.3),
    "mpc-reference": ("mpc", {"mode": "reference", "horizon": 0.2, "intervals": 10}, 0.3),
}


def _run(problem, controller, duration):
    log = problem.simulate(controller, duration=duration, progress="none")
    assert len(log.t) == round(duration / problem.scenario.dt) and not log.diverged and not log.interrupted
    assert np.all(np.isfinite(log.u)) and np.all(np.abs(log.u) <= problem.system.u_max)
    return log


@pytest.mark.parametrize("p", [0.1, 0.5, 1.0])
@pytest.mark.parametrize("case", list(CASES))
def test_level_solver_faults_are_survived_and_counted(case, p):
    name, options, duration = CASES[case]
    problem = lm.load_problem("cart-arm", ["u_max=12"])
    ctrl = problem.controller(name, **options)
    ctrl.solver = FaultySolver(ctrl.solver, p)
    log = _run(problem, ctrl, duration)
    counted = sum(lv.qp_failures for r in log.results for lv in r.levels)
    failed = ctrl.solver.injected + ctrl.solver.genuine
    assert ctrl.solver.injected > 0
    assert counted == failed
    assert summarize(problem, log)["solver_failures"]["total"] == failed
    if p == 1.0:                                   # every step's first QP fails: the nominal input
        assert all(r.fallback is not None and r.fallback.kind is lm.FallbackKind.NOMINAL_INPUT for r in log.results)


@pytest.mark.parametrize("p", [0.1, 0.5, 1.0])
@pytest.mark.parametrize("name", ["nominal", "pd"])
def test_safety_filter_faults_are_survived_and_counted(name, p):
    """With a joint limit the laws' inputs pass the safety filter: its failed solves give gravity
    compensation, counted, and the loop goes on."""
    problem = lm.load_problem("point-mass", ["q_max=[0.2, inf]"])
    law = problem.controller(name)
    law.filter.nearest_first = False          # every projection reaches the faulty slack QP (test below)
    law.filter.solver = FaultySolver(law.filter.solver, p)
    log = _run(problem, law, 3.0)
    counted = sum(r.solver_failures for r in log.results)
    failed = law.filter.solver.injected + law.filter.solver.genuine
    assert law.filter.solver.injected > 0 and counted == failed
    gravity = sum(r.fallback is not None and r.fallback.kind is lm.FallbackKind.GRAVITY for r in log.results)
    assert gravity == failed


def test_the_mpc_warm_start_filter_faults_are_counted():
    problem = lm.load_problem("point-mass", ["q_max=[0.2, inf]"])
    mpc = problem.controller("mpc", mode="realtime")
    mpc.warm_law.filter.nearest_first = False
    mpc.warm_law.filter.solver = FaultySolver(mpc.warm_law.filter.solver, 0.5)
    log = _run(problem, mpc, 2.0)
    solver = mpc.warm_law.filter.solver
    assert solver.injected > 0
    assert summarize(problem, log)["solver_failures"]["filters"] == solver.injected + solver.genuine


@pytest.mark.parametrize("fault", FAULTS)
def test_a_failed_exact_projection_leaves_the_input_to_the_filters_slack_qp(monkeypatch, fault):
    """DAQP's hard projection (the filter's first try) raising, reporting infeasibility or returning
    NaN at every other call: the slack QP answers those projections, so the closed loop is that of the
    filter without the first try wherever the injected calls fall, and nothing is counted as failed."""
    import daqp

    problem = lm.load_problem("point-mass", ["q_max=[0.2, inf]"])
    plain = problem.controller("nominal")
    plain.filter.nearest_first = False
    reference = _run(problem, plain, 3.0)
    calls = [0]
    solve = daqp.solve

    def faulty(*args, **kwargs):
        calls[0] += 1
        if calls[0] % 2:
            return solve(*args, **kwargs)
        if fault == "raise":
            raise EXCEPTIONS[calls[0] % len(EXCEPTIONS)]
        x, fval, exitflag, info = solve(*args, **kwargs)
        return (x, fval, -1, info) if fault == "infeasible" else (np.full_like(x, np.nan), fval, exitflag, info)

    monkeypatch.setattr(daqp, "solve", faulty)
    law = problem.controller("nominal")
    log = _run(problem, law, 3.0)
    assert calls[0] > 10 and law.filter.nearest_solves == (calls[0] + 1) // 2
    assert log.failures == 0 and sum(r.solver_failures for r in log.results) == 0
    assert np.max(np.abs(log.u - reference.u)) <= 1e-6


class InterruptedBackend:
    """A backend whose solver was interrupted by Ctrl-C (as OSQP reports it)."""

    def __init__(self, inner):
        self.inner = inner

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def solve(self):
        raise KeyboardInterrupt("the QP solve was interrupted")


class InterruptingSolver(QPSolver):
    def __init__(self, base: QPSolver, at: int):
        super().__init__(base.name, base.settings, path=base.path)
        self.at = at

    def solve(self, backend):
        return super().solve(InterruptedBackend(backend) if self.calls + 1 == self.at else backend)


def test_an_interrupted_solve_ends_the_run_as_an_interruption_not_a_failure():
    problem = lm.load_problem("cart-arm")
    mpc = problem.controller("mpc", mode="realtime", compiled_sqp=False)
    mpc.solver = InterruptingSolver(mpc.solver, at=12)
    log = problem.simulate(mpc, duration=2.0, progress="none")
    assert log.interrupted and not log.diverged and 0 < len(log.t) < 100
    assert log.failures == 0 and log.fallbacks == 0          # the step in progress is dropped, not failed
    assert "SIGINT" in log.stop_reason


def test_a_controller_that_raises_is_guarded_and_counted():
    problem = lm.load_problem("point-mass", {"duration": 0.5})
    law = problem.controller("nominal")
    calls = {"n": 0}
    real = law.step

    def flaky(t, x, refs):
        calls["n"] += 1
        if calls["n"] % 3 == 0:
            raise RuntimeError("a bug in a controller")
        return real(t, x, refs)

    law.step = flaky
    log = problem.simulate(law, progress="none")
    guarded = [r for r in log.results if r.fallback is not None]
    assert len(log.t) == 25 and len(guarded) == calls["n"] // 3
    assert all(r.fallback.kind is lm.FallbackKind.SIMULATOR_GUARD and "RuntimeError" in r.fallback.cause
               for r in guarded)
    assert all(r.status == (lm.Status.ERROR,) for r in guarded)


def test_input_bounds_hold_exactly_in_every_controller_and_mode():
    """With binding bounds the applied inputs never exceed them (solvers' round-off is clipped, and
    reported when it is larger than round-off)."""
    worst = {}
    short = {"horizon": 0.2, "intervals": 10}
    for name, options in [("nominal", {}), ("pd", {}), ("pointwise", {}), ("mpc", short), ("mpc", {"mode": "realtime"}),
                          ("mpc", {"mode": "converged", **short})]:
        problem = lm.load_problem("cart-arm", ["u_max=6", "duration=0.4"])
        log = problem.simulate(problem.controller(name, **options), progress="none")
        worst[f"{name} {options}"] = float(np.max(np.abs(log.u) - 6.0))
        assert np.max(np.abs(log.u)) >= 6.0 - 1e-9, "the bounds are meant to bind in this scenario"
    assert max(worst.values()) <= 1e-12, worst


@pytest.mark.parametrize("controller", ["mpc", "pointwise"])
@pytest.mark.parametrize("rates", [[], ["rate_max=[2, 2, 2]"]])
def test_a_numerical_failure_outside_the_qps_gives_gravity_within_the_bounds(controller, rates, monkeypatch):
    """An arithmetic error inside the step (here: the nominal rollout or u_ref failing at every call)
    is one counted failure whose input is G(q), clipped into U (u_max = 6) and, with rate bounds, into
    the first step's rate box; the controller keeps working at the next step."""
    problem = lm.load_problem("cart-arm", ["u_max=6", *rates])
    ctrl = problem.controller(controller, horizon=0.2, intervals=10) if controller == "mpc" \
        else problem.controller(controller)
    refs, x = problem.references(), np.concatenate([problem.scenario.q0, problem.scenario.dq0])
    first = ctrl.step(0.0, x, refs)

    def broken(*args, **kwargs):
        raise ZeroDivisionError("injected")

    import lexmpc.controllers.mpc.controller as mpc_module
    if controller == "mpc":      # compiled or numpy, the nominal rollout goes through this function
        monkeypatch.setattr(mpc_module, "nominal_rollout", broken)
    else:
        ctrl.reference_input = broken
    out = ctrl.step(0.02, x, refs)
    assert out.failures == 1 and out.fallback is not None and out.fallback.kind is lm.FallbackKind.GRAVITY
    assert "ZeroDivisionError" in out.fallback.cause
    lo, hi = -6.0 * np.ones(3), 6.0 * np.ones(3)
    if rates:
        lo, hi = np.maximum(lo, first.u - 2 * 0.02), np.minimum(hi, first.u + 2 * 0.02)
    assert np.all(out.u >= lo - 1e-15) and np.all(out.u <= hi + 1e-15)
    expected = np.clip(problem.system.gravity(x[:3]), lo, hi)
    assert np.allclose(out.u, expected, atol=1e-12)
    if controller == "mpc":
        monkeypatch.undo()
    else:
        del ctrl.reference_input                  # the class's method again
    assert ctrl.step(0.04, x, refs).fallback is None
