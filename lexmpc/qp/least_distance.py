"""A dense QP without its simple bounds, reduced to a least-distance problem of the size of its rows.

For min 1/2 z^T H z + q^T z s.t. lower <= C z <= upper with H = L L^T (C has m rows, m << n),

    z = z_u + L^-T w,   z_u = -H^-1 q:    1/2 z^T H z + q^T z = 1/2 |w|^2 + const,
    C z = C z_u + M w,  M = C L^-T;   with M^T = Q R (thin QR), w = Q v and the optimum has no part
    of w outside range(Q):

    min 1/2 |v|^2   s.t.   lower - C z_u <= R^T v <= upper - C z_u          (m variables, m rows)

which DAQP solves in microseconds; its multipliers are those of the rows of C (the constraints are
the same functions of z in other coordinates). The price is one Cholesky factorization of H and
triangular solves (LAPACK), against DAQP's own factorization and its inverse for the simple bounds.
:class:`lexmpc.qp.dense.DenseBackend` uses it for large dense QPs and keeps the answer only when it
satisfies the simple bounds: then it is the solution of the whole QP (removing constraints that the
optimum satisfies does not move the optimum of a convex problem), exact on its active set as DAQP's
own; otherwise the whole QP goes to DAQP.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import LinAlgError, cho_solve, cholesky, solve_triangular


def solve_rows_only(H: np.ndarray, q: np.ndarray, C: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                    settings: dict | None = None) -> tuple[str, np.ndarray | None, np.ndarray | None]:
    """(status, z, multipliers of the rows of C) of the QP of the module docstring.

    Args:
        H: the Hessian (n, n), symmetric positive definite.
        q: the linear term (n,).
        C: the rows (m, n).
        lower: their lower bounds (m,), -inf for none.
        upper: their upper bounds (m,), inf for none.
        settings: DAQP's keyword settings.

    Returns:
        ``("optimal", z, lam)``, or a status other than "optimal" with None (H not positive
        definite, DAQP's exit flag).
    """
    import daqp
    try:
        L = cholesky(H, lower=True, check_finite=False)
    except LinAlgError:
        return "not_positive_definite", None, None
    z_u = -cho_solve((L, True), q, check_finite=False)
    m = C.shape[0]
    if m == 0:
        return "optimal", z_u, np.zeros(0)
    Mt = solve_triangular(L, C.T, lower=True, check_finite=False)      # L^-1 C^T = M^T (n, m)
    Q, R = np.linalg.qr(Mt)
    d = C @ z_u
    v, _, exitflag, info = daqp.solve(np.eye(m), np.zeros(m), np.ascontiguousarray(R.T), upper - d, lower - d,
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

