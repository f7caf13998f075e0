"""The CasADi/IPOPT reference solver: the symbolic cart-arm equals the numpy plugin, and IPOPT solves
the same level problems of Algorithm 1 as lexmpc's SQP (same solutions, no lower-cost point missed)."""
import dataclasses

import numpy as np
import pytest

ca = pytest.importorskip("casadi", reason="the CasADi/IPOPT reference solver needs casadi (pip install casadi)")

from helpers import random_states  # noqa: E402

from lexmpc import Hierarchy, LexMPC, Output, SpecError, Status, TaskSpace, load_problem  # noqa: E402
from lexmpc.controllers.mpc.horizon import Grid, nominal_rollout, terminal_values  # noqa: E402
from lexmpc.controllers.mpc.level_nlp import LevelNLP  # noqa: E402
from lexmpc.controllers.mpc.sqp import solve_sqp  # noqa: E402
from lexmpc.controllers.rows import first_step_rows  # noqa: E402
from lexmpc.experiments.casadi_model import output_functions  # noqa: E402
from lexmpc.experiments.ipopt_reference import IpoptLexMPC  # noqa: E402
from lexmpc.model.discretization import rk4_zoh  # noqa: E402
from lexmpc.model.symbolic import rk4_function, xdot_function  # noqa: E402
from lexmpc.problems.cart_arm import CartArm  # noqa: E402

TOL = 1e-12
#: the statuses of a usable MPC level solution
SUCCESS = {Status.CONVERGED, Status.MAX_ITER, Status.STALLED, Status.PARTIAL, Status.WARM_START, Status.DEADLINE}


def _close(a, b, tol=TOL):
    a, b = np.asarray(a, float).reshape(np.shape(b)), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / (1.0 + np.abs(b))))


@pytest.mark.parametrize("overrides", [{}, {"m0": 3.0, "L1": 1.3, "L2": 0.7, "l1": 0.4, "I2": 0.05, "hc": 0.25}])
def test_casadi_cart_arm_equals_the_numpy_plugin(overrides, rng):
    problem = load_problem("cart-arm", overrides)        # the CartArm and its outputs carry their CasADi twins
    arm = problem.system
    f = xdot_function(arm)
    step = rk4_function(arm, 0.02, 3)
    outs = [(t.output, *output_functions(arm, t.output)) for t in problem.hierarchy.tasks]
    q, dq = random_states(rng, 200)
    u = rng.uniform(-20.0, 20.0, (200, 3))
    worst = {"xdot": 0.0, "rk4": 0.0, "h": 0.0, "J": 0.0}
    for k in range(200):
        x = np.concatenate([q[k], dq[k]])
        worst["xdot"] = max(worst["xdot"], _close(f(x, u[k]), arm.xdot(x, u[k])))
        worst["rk4"] = max(worst["rk4"], _close(step(x, u[k]), rk4_zoh(arm, x, u[k], 0.02, 3)))
        for out, h, J in outs:
            worst["h"] = max(worst["h"], _close(h(q[k]), out.value(q[k])))
            worst["J"] = max(worst["J"], _close(J(q[k]), out.jacobian(q[k])))
    assert max(worst.values()) <= TOL, worst
    assert {t.output.name for t in problem.hierarchy.tasks} == {"cart", "ee", "theta1"}


def test_a_system_whose_equations_are_not_symbolic_is_rejected():
    problem = load_problem("cart-arm")

    class OpaqueCartArm(CartArm):
        """The cart-arm with M(q) through np.linalg (as a C++ library would): no symbolic form."""

        def mass_matrix(self, q):
            return np.linalg.inv(np.linalg.inv(super().mass_matrix(q)))

    with pytest.raises(SpecError) as e:
        IpoptLexMPC(OpaqueCartArm(), problem.hierarchy)
    assert e.value.field == "system.casadi_xdot"
    # the state equation runs on symbols, the cart task's output does not (it converts to float)
    cart = problem.hierarchy["cart"]
    plain = Output(lambda q: np.asarray(q, dtype=float)[..., :1], cart.dim, jacobian=cart.output.jacobian,
                   jdot_dq=cart.output.jdot_dq, name="cart")
    hierarchy = Hierarchy([[dataclasses.replace(t, output=plain) if t.name == "cart" else t for t in level]
                           for level in problem.hierarchy.levels])
    with pytest.raises(SpecError) as e:
        IpoptLexMPC(problem.system, hierarchy)
    assert e.value.field == "cart.output.casadi_h"
    with pytest.raises(SpecError):
        IpoptLexMPC(problem.system, problem.hierarchy, hessian="newton")


@pytest.fixture(scope="module")
def case():
    """The case study (with its CasADi twins), and 3 states of a short nominal closed loop."""
    problem = load_problem("cart-arm", {"duration": 2.0})
    log = problem.simulate(problem.controller("nominal"), progress=False)
    refs = problem.references()
    return problem, refs, [(log.t[k], log.x[k]) for k in (0, 40, 80)]


def test_ipopt_levels_agree_with_the_converged_sqp(case):
    problem, refs, states = case
    sysm, H = problem.system, problem.hierarchy
    ipopt = IpoptLexMPC(sysm, H)
    mpc = LexMPC(sysm, H, mode="converged")
    worst = {"step u0": 0.0, "level U": 0.0}
    for t, x in states:
        plan = ipopt.plan(t, x, refs)
        assert [lv.status for lv in plan.levels] == ["Solve_Succeeded"] * 2 and plan.fallback is None
        mpc.reset()
        r = mpc.step(t, x, refs)
        assert r.fallback is None and all(s in SUCCESS for s in r.status)
        for lv, report in zip(plan.levels, r.levels):
            worst["step u0"] = max(worst["step u0"], float(np.max(np.abs(lv.u0 - np.array(report.u0)))))
        assert np.max(np.abs(plan.u - r.u)) < 1e-5

        # each level on the same data (x, bounds and rows from IPOPT's previous level), by the SQP
        grid = Grid.build(t, mpc.h, mpc.N, refs, H.names)
        ts = TaskSpace(sysm, H, t, x, refs.at(t))
        X_prev, U_prev = nominal_rollout(sysm, mpc.nominal.kappa, x, grid, refs, mpc.substeps)
        for level, lv in zip(mpc.levels, plan.levels):
            lp = LevelNLP(sysm, level.cost_tasks, H.tasks, grid, x, mpc.phi, mpc.substeps,
                          V_bound=terminal_values(sysm, H.tasks, X_prev[-1], grid))
            rows = first_step_rows(ts, H, level.p, U_prev[0])

            def slack(u0, rows=rows, level=level):
                return level.slack_cost(rows, u0)

            sol = solve_sqp(level.qp, mpc.solver, lp, rows, U_prev, slack, mpc.sqp.max_iter, mpc.sqp.tol)
            assert sol.status in SUCCESS and lp.acceptable(sol.X)
            worst["level U"] = max(worst["level U"], float(np.max(np.abs(sol.U - lv.U))))
            # IPOPT's problem is the SQP's: same bounds, same cost, its point feasible and no worse
            assert np.allclose(lv.V_bound, lp.V_bound, rtol=1e-12, atol=0.0)
            X_ip = lp.rollout(lv.U)
            assert np.max(np.abs(X_ip - lv.X)) < 1e-9                      # multiple shooting closed
            cost_ip = lp.stage_cost(X_ip, lv.U) + slack(lv.u0)
            assert abs(lv.objective - cost_ip) <= 1e-9 * (1.0 + cost_ip)
            assert cost_ip <= lp.stage_cost(sol.X, sol.U) + slack(sol.U[0]) + 1e-9 * (1.0 + cost_ip)
            assert np.all(lp.violation(X_ip) <= 1e-12)
            assert np.all(rows.Gh @ lv.u0 - rows.hh <= 1e-9 * (1.0 + np.abs(rows.hh)))
            X_prev, U_prev = lv.X, lv.U
    assert max(worst.values()) < 1e-5, worst
