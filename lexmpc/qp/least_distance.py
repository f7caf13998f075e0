"""A dense QP without its simple bounds, reduced to a least-distance problem of the size of its rows.

For min 1/2 z^T H z + q^T z s.t. lower <= C z <= upper with H = L L^T (C has m rows, m << n),

    z = z_u + L^-T w,   z_u = -H^-1 q:    1/2 z^T H z + q^T z = 1/2 |w|^2 + const,
    C z = C z_u + M w,  M = C L^-T;   with M^T = Q R (thin QR), w = Q v and the optimum has no part
    of w outside range(Q):

    min 1/2 |v|^2   s.t.   lower - C z_u <= R^T v <= upper - C z_u          (m variables, m rows)

which DAQP solves in microseconds; its multipliers are those of the rows of C (the constraints are
the same functions of z in other coordinates). The price is one Cholesky factorization of H and
triangular solves (LAPACK), against DAQP's own factorization and its inverse for the simple bounds.
:func:`solve_by_row_generation` solves it on a working set of the rows, grown by the rows its optimum
breaks. :class:`lexmpc.qp.dense.DenseBackend` uses it for large dense QPs and keeps the answer only
when it breaks no row and no simple bound: then it is the solution of the whole QP (removing
constraints that the optimum satisfies does not move the optimum of a convex problem), exact on its
active set as DAQP's own; otherwise the whole QP goes to DAQP.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular


def solve_rows_only(H: np.ndarray, q: np.ndarray, C: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    settings: dict | None = None,
                    factor: np.ndarray | None = None) -> tuple[str, np.ndarray | None, np.ndarray | None]:
    """(status, z, multipliers of the rows of C) of the QP of the module docstring.

    Args:
        H: the Hessian (n, n), symmetric positive definite.
        q: the linear term (n,).
        C: the rows (m, n).
        lower: their lower bounds (m,), -inf for none.
        upper: their upper bounds (m,), inf for none.
        settings: DAQP's keyword settings.
        factor: the lower Cholesky factor L of H when the caller has it.

    Returns:
        ``("optimal", z, lam)``, or a status other than "optimal" with None (H not positive
        definite, DAQP's exit flag).
    """
    import daqp
    if factor is None:
        try:
            factor = cholesky(H, lower=True, check_finite=False)
        except LinAlgError:
            return "not_positive_definite", None, None
    L = factor
    z_u = -cho_solve((L, True), q, check_finite=False)
    m = C.shape[0]
    if m == 0:
        return "optimal", z_u, np.zeros(0)
    Mt = solve_triangular(L, C.T, lower=True, check_finite=False)      # L^-1 C^T = M^T (n, m)
    Q, R = np.linalg.qr(Mt)
    d = C @ z_u
    k = R.shape[0]                                                     # min(n, m)
    v, _, exitflag, info = daqp.solve(np.eye(k), np.zeros(k), np.ascontiguousarray(R.T), upper - d, lower - d,
                                      **(settings or {}))
    if exitflag != 1:
        return f"exitflag_{int(exitflag)}", None, None
    z = z_u + solve_triangular(L, Q @ np.asarray(v, float), lower=True, trans="T", check_finite=False)
    return "optimal", z, np.asarray(info["lam"], float)


def within_bounds(z: np.ndarray, lower: np.ndarray, upper: np.ndarray, rtol: float = 1e-12) -> bool:
    """True when z lies within [lower, upper] up to ``rtol`` (1 + |bound|)."""
    with np.errstate(invalid="ignore"):
        return bool(np.all(z <= upper + rtol * (1.0 + np.abs(upper)))
                    and np.all(z >= lower - rtol * (1.0 + np.abs(lower))))


def violated_rows(C: np.ndarray, z: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                  rtol: float = 1e-12) -> np.ndarray:
    """Indices of the rows of C that z breaks (beyond ``rtol`` (1 + |bound|))."""
    r = C @ z
    with np.errstate(invalid="ignore"):
        bad = (r > upper + rtol * (1.0 + np.abs(upper))) | (r < lower - rtol * (1.0 + np.abs(lower)))
    return np.nonzero(bad)[0]


def solve_by_row_generation(H: np.ndarray, q: np.ndarray, C: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                            start: np.ndarray, settings: dict | None = None, max_rows: int | None = None,
                            rounds: int = 8,
                            factor: np.ndarray | None = None) -> tuple[str, np.ndarray | None, np.ndarray | None]:
    """The QP of :func:`solve_rows_only` on a working set of its rows, grown by the rows its optimum
    breaks until it breaks none: then that optimum is the QP's own (a relaxation's optimum that is
    feasible is optimal), with zero multipliers on the rows left out.

    Args:
        H: the Hessian (n, n), symmetric positive definite.
        q: the linear term (n,).
        C: the rows (m, n).
        lower: their lower bounds (m,), -inf for none.
        upper: their upper bounds (m,), inf for none.
        start: the rows to start from (say, those active at the last solve).
        settings: DAQP's keyword settings.
        max_rows: give up (status "too_many_rows") when the working set would exceed this.
        rounds: give up (status "rounds") after this many solves.
        factor: the lower Cholesky factor L of H when the caller has it.

    Returns:
        ``(status, z, lam)`` with lam over every row of C; status "optimal" or why not.
    """
    L = factor
    if L is None:
        try:
            L = cholesky(H, lower=True, check_finite=False)
        except LinAlgError:
            return "not_positive_definite", None, None
    m = C.shape[0]
    limit = m if max_rows is None else max_rows
    work = np.unique(np.asarray(start, dtype=int))
    for _ in range(rounds):
        status, z, lam_w = solve_rows_only(H, q, C[work], lower[work], upper[work], settings, factor=L)
        if status != "optimal" or z is None or lam_w is None:
            return status, None, None
        bad = violated_rows(C, z, lower, upper)
        if bad.size == 0:
            lam = np.zeros(m)
            lam[work] = lam_w
            return "optimal", z, lam
        work = np.union1d(work, bad)
        if work.size > limit:
            return "too_many_rows", None, None
    return "rounds", None, None
