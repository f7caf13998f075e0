"""Dynamics compiled as called blocks (lexmpc/model/symbolic_blocks.py): the LDL^T solve, the forward
dynamics and their analytic derivatives against Pinocchio (aba, computeABADerivatives) and against a
teaching system's numpy equations, the RK4 blocks against the numpy RK4 and its chained Jacobians
(the blocks' nominal law against the numpy law: tests/test_pinocchio_symbolic.py)."""
import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from lexmpc.model.discretization import rk4_zoh, rk4_zoh_jacobians  # noqa: E402
from lexmpc.model.symbolic_blocks import dynamics_blocks, ldl_solve, rk4_blocks  # noqa: E402
from lexmpc.problem import load_problem  # noqa: E402


def _problem(name):
    try:
        return load_problem(name)
    except Exception as exc:            # the Panda needs the extra 'pin' and example-robot-data
        pytest.skip(str(exc))


def test_ldl_solve_equals_numpy_on_random_spd_matrices():
    rng = np.random.default_rng(0)
    M, B = ca.SX.sym("M", 5, 5), ca.SX.sym("B", 5, 3)
    f = ca.Function("s", [M, B], [ldl_solve(M, B)])
    for _ in range(20):
        A = rng.normal(size=(5, 5))
        S, Bv = A @ A.T + 0.1 * np.eye(5), rng.normal(size=(5, 3))
        assert np.abs(np.array(f(S, Bv)) - np.linalg.solve(S, Bv)).max() < 1e-10 * np.abs(np.linalg.solve(S, Bv)).max()


def test_panda_blocks_equal_pinocchios_aba_and_its_analytic_derivatives():
    problem = _problem("panda")
    s = problem.system
    pin = s.pin
    fd, fdj = dynamics_blocks(s)
    rng = np.random.default_rng(1)
    worst = {"ddq": 0.0, "d/dq": 0.0, "d/ddq": 0.0, "Minv": 0.0}
    n = s.n
    for _ in range(200):
        q, v, u = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-20, 20, n)
        d_q, d_v, d_u = pin.computeABADerivatives(s.model, s.data, q, v, u)
        Minv = np.triu(d_u) + np.triu(d_u, 1).T
        xdot = np.array(fd(np.concatenate([q, v]), u)).ravel()
        f, Fx, Fu = (np.array(a) for a in fdj(np.concatenate([q, v]), u))
        ddq = pin.aba(s.model, s.data, q, v, u)
        scale = 1 + np.abs(ddq).max()
        worst["ddq"] = max(worst["ddq"], np.abs(xdot[n:] - ddq).max() / scale,
                           np.abs(f.ravel()[n:] - ddq).max() / scale)
        assert np.array_equal(xdot[:n], v) and np.array_equal(Fx[:n, n:], np.eye(n)) and not Fx[:n, :n].any()
        worst["d/dq"] = max(worst["d/dq"], np.abs(Fx[n:, :n] - d_q).max() / (1 + np.abs(d_q).max()))
        worst["d/ddq"] = max(worst["d/ddq"], np.abs(Fx[n:, n:] - d_v).max() / (1 + np.abs(d_v).max()))
        worst["Minv"] = max(worst["Minv"], np.abs(Fu[n:] - Minv).max() / (1 + np.abs(Minv).max()))
    print("panda blocks against pinocchio (relative):", worst)
    assert max(worst.values()) < 1e-12


@pytest.mark.parametrize("name", ["cart-arm", "panda"])
def test_rk4_blocks_equal_the_numpy_rk4_and_its_jacobians(name):
    problem = _problem(name)
    s = problem.system
    h = 0.02
    phi, phi_jac = rk4_blocks(*dynamics_blocks(s), s.nx, s.nu, h, 2)
    rng = np.random.default_rng(2)
    x0, _ = problem.scenario.validated(s, problem.hierarchy)
    for _ in range(20):
        x, u = x0 + rng.uniform(-0.3, 0.3, s.nx), rng.uniform(-5, 5, s.nu)
        xn, A, B = rk4_zoh_jacobians(s, x, u, h, 2)
        assert np.abs(np.array(phi(x, u)).ravel() - rk4_zoh(s, x, u, h, 2)).max() < 1e-12 * (1 + np.abs(xn).max())
        y, Ab, Bb = (np.array(a) for a in phi_jac(x, u))
        assert np.abs(y.ravel() - xn).max() < 1e-12 * (1 + np.abs(xn).max())
        assert np.abs(Ab - A).max() < 1e-9 * (1 + np.abs(A).max())       # numpy: complex step or analytic
        assert np.abs(Bb - B).max() < 1e-9 * (1 + np.abs(B).max())


def test_the_pandas_horizon_compiles_in_blocks_and_its_clf_rows_agree_with_the_task_space():
    """The Panda's whole horizon (its blocks, the nominal law, the CLF rows, the shifted warm start)
    stays within the instruction bound, so that the MPC runs it compiled; its CLF row terms at x(t)
    equal the task space's (Pinocchio) at random states: the position and posture rows to rounding,
    the orientation's to the accuracy of the numpy Jdot dq, whose d/dt Jlog3 is a central difference
    (the compiled one is differentiated exactly)."""
    from lexmpc.controllers.mpc.compiled_horizon import MAX_BLOCK_INSTRUCTIONS, build_compiled_horizon
    from lexmpc.controllers.mpc.horizon import Grid
    from lexmpc.controllers.rows import ClfRowsAt
    from lexmpc.tasks.taskspace import TaskSpace
    problem = _problem("panda")
    s, H = problem.system, problem.hierarchy
    ch, why = build_compiled_horizon(s, H, 25, 0.02, 1)
    assert ch is not None and ch.blocks and ch.has_shift, why
    assert ch.instructions <= MAX_BLOCK_INSTRUCTIONS
    refs = problem.references()
    rng = np.random.default_rng(2)
    worst = {t.name: 0.0 for t in H.tasks}
    for _ in range(100):
        x = np.concatenate([problem.x0[:s.n] + rng.uniform(-0.5, 0.5, s.n), rng.uniform(-1.0, 1.0, s.n)])
        grid = Grid.build(0.0, 0.02, 25, refs, H.names)
        got, want = ch.clf_rows(x, grid), ClfRowsAt.of(TaskSpace(s, H, 0.0, x, refs.at(0.0)))
        for t in H.tasks:
            (g, c), (g0, c0) = got.take([t]), want.take([t])
            scale = 1.0 + np.abs(g0).max() + abs(c0[0])
            worst[t.name] = max(worst[t.name], float(np.abs(g - g0).max() + np.abs(c - c0).max()) / scale)
    print("panda: compiled CLF rows against the task space (relative):", worst)
    assert max(v for k, v in worst.items() if k != "orientation") < 1e-12
    assert worst["orientation"] < 1e-8
