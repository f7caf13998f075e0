"""The dense QP without its simple bounds as a least-distance problem (lexmpc/qp/least_distance.py):
equal to DAQP on the whole QP (solution and multipliers) when the simple bounds are inactive, and the
whole QP handed to DAQP when the rows-only optimum breaks them (lexmpc/qp/dense.py)."""
import numpy as np
import pytest

daqp = pytest.importorskip("daqp")

from lexmpc.qp.dense import ROWS_ONLY_FROM, DenseBackend, DenseQP  # noqa: E402
from lexmpc.qp.least_distance import solve_by_row_generation, solve_rows_only, within_bounds  # noqa: E402


def _qp(rng, n, m, box):
    A = rng.normal(size=(n, n))
    H = A @ A.T / n + 0.1 * np.eye(n)
    q = rng.normal(size=n)
    C = rng.normal(size=(m, n))
    z0 = rng.normal(size=n)                       # a point inside every row: the QP is feasible
    lo, up = C @ z0 - rng.uniform(0.0, 1.0, m), C @ z0 + rng.uniform(0.0, 1.0, m)
    lo[::3] = -np.inf                              # one-sided rows too
    return H, q, C, np.r_[-box * np.ones(n), lo], np.r_[box * np.ones(n), up]


@pytest.mark.parametrize("seed", range(10))
def test_rows_only_equals_daqp_on_the_whole_qp_when_the_bounds_are_inactive(seed):
    rng = np.random.default_rng(seed)
    n, m = 120, 6
    H, q, C, lo, up = _qp(rng, n, m, box=1e3)
    x, _, flag, info = daqp.solve(H, q, C, up, lo)
    assert flag == 1
    status, z, lam = solve_rows_only(H, q, C, lo[n:], up[n:])
    assert status == "optimal" and within_bounds(z, lo[:n], up[:n])
    assert np.abs(z - x).max() < 1e-10 * (1 + np.abs(x).max())
    ref = np.asarray(info["lam"])[n:]
    assert np.abs(lam - ref).max() < 1e-9 * (1 + np.abs(ref).max())
    assert np.any(np.abs(ref) > 1e-6)              # some rows are active: the test is not empty


def test_the_backend_keeps_the_rows_only_answer_or_solves_the_whole_qp():
    rng = np.random.default_rng(11)
    n = max(ROWS_ONLY_FROM, 120)
    for box, reduced in ((1e3, 1), (0.05, 0)):     # loose bounds: rows only; tight: the whole QP
        H, q, C, lo, up = _qp(rng, n, 6, box)
        C = 0.01 * C                               # rows that stay feasible inside the tight box
        lo[n:], up[n:] = np.minimum(lo[n:], -0.05), np.maximum(up[n:], 0.05)
        backend = DenseBackend(DenseQP(H, q, C, lo, up, nb=n), "DAQP")
        assert backend.solve().ok
        x, _, flag, info = daqp.solve(H, q, C, up, lo)
        assert flag == 1 and backend.rows_only == reduced
        assert np.abs(backend.z - x).max() < 1e-9 * (1 + np.abs(x).max())
        assert np.abs(backend.lam - np.asarray(info["lam"])[n:]).max() < 1e-8 * (1 + np.abs(info["lam"]).max())
        assert within_bounds(backend.z[:n], lo[:n], up[:n], 1e-9)


def test_a_hessian_that_is_not_positive_definite_is_reported_not_raised():
    H = -np.eye(4)
    status, z, lam = solve_rows_only(H, np.ones(4), np.ones((1, 4)), np.array([-1.0]), np.array([1.0]))
    assert status == "not_positive_definite" and z is None and lam is None


def test_row_generation_equals_daqp_on_a_qp_with_many_inactive_rows():
    """Hundreds of rows of which a few are active (the joint limits along a horizon): the working set
    grows by the broken rows only, and the answer is DAQP's on the whole QP."""
    rng = np.random.default_rng(5)
    n, m = 150, 400
    H, _, C, lo, up = _qp(rng, n, m, box=1e3)
    z0 = rng.normal(size=n)
    q = -H @ (z0 + 0.05 * rng.normal(size=n))              # the unconstrained optimum near z0
    width = np.where(rng.uniform(size=m) < 0.03, 1e-3, 10.0)  # about 3% of the rows tight around z0
    lo[n:], up[n:] = C @ z0 - width, C @ z0 + width
    x, _, flag, info = daqp.solve(H, q, C, up, lo)
    assert flag == 1
    ref = np.asarray(info["lam"])[n:]
    status, z, lam = solve_by_row_generation(H, q, C, lo[n:], up[n:], start=np.arange(4))
    assert status == "optimal"
    assert np.abs(z - x).max() < 1e-10 * (1 + np.abs(x).max())
    assert np.abs(lam - ref).max() < 1e-9 * (1 + np.abs(ref).max())
    assert 0 < np.count_nonzero(ref) < 40
    backend = DenseBackend(DenseQP(H, q, C, lo, up, nb=n), "DAQP")
    assert backend.solve().ok and backend.rows_only == 1
    assert backend.solve().ok and backend.rows_only == 2           # the second starts from the active rows
    assert np.abs(backend.z - x).max() < 1e-10 * (1 + np.abs(x).max())


@pytest.mark.parametrize("n", [40, max(ROWS_ONLY_FROM, 120)])
def test_a_prepared_factorization_gives_the_solve_of_the_same_qp(n):
    """DenseBackend.prepare(H) before the rest of the data (the real-time iteration's preparation):
    the next solve with that H uses it (DAQP's Model below ROWS_ONLY_FROM variables, the Cholesky
    factor from there on) and equals the unprepared solve; a solve whose H differs ignores it."""
    rng = np.random.default_rng(n)
    H, q, C, lo, up = _qp(rng, n, 6, box=1e3)
    plain = DenseBackend(DenseQP(H.copy(), q.copy(), C.copy(), lo.copy(), up.copy(), nb=n), "DAQP")
    assert plain.solve().ok
    qp = DenseQP(H.copy(), np.zeros(n), np.zeros_like(C), lo.copy(), up.copy(), nb=n)
    prepared = DenseBackend(qp, "DAQP", {"primal_tol": 1e-10})
    prepared.prepare(H)                            # the rows and q are not known yet
    qp.q[:], qp.C[:] = q, C
    assert prepared.solve().ok and prepared.prepared_solves == 1
    tol = 0.0 if n >= ROWS_ONLY_FROM else 1e-10    # the same factor and the same calls from 100 on
    assert np.abs(prepared.z - plain.z).max() <= tol * (1 + np.abs(plain.z).max())
    assert np.abs(prepared.lam - plain.lam).max() <= 10 * tol * (1 + np.abs(plain.lam).max())
    prepared.prepare(H)
    qp.H[:] = H + 0.5 * np.eye(n)                  # another Hessian: the preparation is not used
    assert prepared.solve().ok and prepared.prepared_solves == 1
    x, _, flag, _ = daqp.solve(qp.H, q, C, up, lo)
    assert flag == 1 and np.abs(prepared.z - x).max() < 1e-9 * (1 + np.abs(x).max())
