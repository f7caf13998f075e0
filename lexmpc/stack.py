"""The dynamically consistent null-space stack (31)-(38), solved level by level.

    N_1 = I,  N_{p+1} = (I - N_p J_p^T Jbar_p^T) N_p                 (31)
    Jbar_p = M^-1 J_p^T Lambda_p                                     (32)
    Lambda_p = (J_p M^-1 N_p J_p^T)^-1                               (33)
    u = sum_p N_p J_p^T tau_p = T(q) tau                             (35)
    ddy = A tau + b,  A block lower-triangular                       (36)-(38)

Departure from the paper (see docs/nominal.md): A is singular whenever the tasks have more dimensions
than the robot has degrees of freedom (the paper's own case study: 4 > 3, so N_3 = 0 and Lambda_3
does not exist). We never form A^-1. Because A is block lower-triangular, (39) is solved by forward
substitution, one level at a time:

    tau_p = W_p^sr ( a_p - b_p - J_p M^-1 sum_{j<p} N_j J_j^T tau_j ),   W_p = J_p M^-1 N_p J_p^T

with W_p^sr a singularity-robust inverse that equals W_p^-1 away from singular values and is damped
only near them. The projectors N_p use the exact pseudo-inverse of W_p (eigenvalues below a tiny rank
cut are zero), so J_i M^-1 N_j = 0 (34) holds for i < j whatever the damping: strict priority is kept
exactly, torques stay bounded through singularities, and nothing becomes inf or NaN.
"""
from __future__ import annotations

import numpy as np

#: eigenvalues of W_p below RANK_CUT * s_ref count as zero (s_ref = largest eigenvalue of J_p M^-1 J_p^T)
RANK_CUT = 1e-9
#: damping acts on eigenvalues below DAMPING_THRESHOLD * s_ref (selective damping, 0 above it)
DAMPING_THRESHOLD = 1e-2


def sr_inverse(W: np.ndarray, s_ref: float, threshold: float = DAMPING_THRESHOLD):
    """Singularity-robust inverse of a symmetric PSD W, and the exact pseudo-inverse used for N.

    On an eigenvalue s: 1/s for s >= s_t = threshold * s_ref; s / (s^2 + rho^2) below, with
    rho^2 = s_t^2 (1 - (s / s_t)^2), continuous at s_t and 0 at s = 0 (the gain is at most about 1/s_t).
    Returns ``(W_sr, W_pinv, s_min_ratio)``.
    """
    s, U = np.linalg.eigh(W)
    s_t = threshold * s_ref
    cut = RANK_CUT * s_ref
    pinv_s = np.where(s > cut, 1.0 / np.where(s > cut, s, 1.0), 0.0)
    rho2 = np.where(s < s_t, s_t**2 * (1.0 - (np.clip(s, 0.0, None) / s_t) ** 2), 0.0)
    sr_s = np.where(s > cut, np.clip(s, 0.0, None) / (s**2 + rho2 + (s <= cut)), 0.0)
    return (U * sr_s) @ U.T, (U * pinv_s) @ U.T, float(max(s.min(), 0.0) / s_ref)


class NullSpaceStack:
    """N_p, W_p = Lambda_p^-1 and their inverses for one state; ``solve`` gives u for task accelerations."""

    def __init__(self, Minv: np.ndarray, level_jacobians: list[np.ndarray], threshold: float = DAMPING_THRESHOLD):
        n = Minv.shape[0]
        self.Minv, self.J = Minv, level_jacobians
        self.N: list[np.ndarray] = []
        self.W_sr: list[np.ndarray] = []
        self.conditioning: list[float] = []    # smallest eigenvalue of W_p relative to s_ref
        N = np.eye(n)
        for J in level_jacobians:
            self.N.append(N)
            JMinv = J @ Minv
            s_ref = max(float(np.linalg.eigvalsh(JMinv @ J.T).max()), np.finfo(float).tiny)
            JMinvN = JMinv @ N
            W = JMinvN @ J.T
            W = 0.5 * (W + W.T)
            W_sr, W_pinv, ratio = sr_inverse(W, s_ref, threshold)
            self.W_sr.append(W_sr)
            self.conditioning.append(ratio)
            # (31) with (32)-(33): N_{p+1} = N_p - N_p J_p^T Lambda_p J_p M^-1 N_p
            N = N - (N @ J.T) @ (W_pinv @ JMinvN)
        self.N_last = N

    def T(self) -> np.ndarray:
        """T(q) = [J_1^T, N_2 J_2^T, ..., N_k J_k^T] (35)."""
        return np.hstack([N @ J.T for N, J in zip(self.N, self.J)])

    def solve(self, accel: list[np.ndarray], b: list[np.ndarray]):
        """u with ddy_p = accel_p for every level it can serve, by forward substitution over levels.

        ``accel[p]`` is the wanted task acceleration of level p, ``b[p]`` its drift (37). Returns
        ``(u, taus)``.
        """
        u = np.zeros(self.Minv.shape[0])
        taus = []
        for N, J, W_sr, a, bp in zip(self.N, self.J, self.W_sr, accel, b):
            r = a - bp - J @ (self.Minv @ u)        # what level p still needs after the levels above
            tau = W_sr @ r
            u = u + N @ (J.T @ tau)
            taus.append(tau)
        return u, taus
