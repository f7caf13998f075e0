"""Derivatives of batched functions: complex step where the function allows it, else central differences.

Complex step: for an analytic f, df/dx e_j = Im f(x + i h e_j) / h with no subtractive cancellation, so
h = 1e-30 gives derivatives exact to machine precision. Central differences (h ~ 6e-6 relative) are the
fallback for functions that cannot take complex input; their error is about 1e-10 relative.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

#: a batched function of arrays (..., n) -> (..., m)
Batched = Callable[[np.ndarray], np.ndarray]

CS_STEP = 1e-30
FD_STEP = 6e-6


def jacobian(fun: Batched, x: np.ndarray, complex_step: bool = True) -> np.ndarray:
    """D fun / d x for ``x`` of shape (..., n) and ``fun(x)`` of shape (..., m); returns (..., m, n).

    ``fun`` must be batched: it is called once on an array of shape (..., n, n) holding the n
    perturbed copies of every x (twice for central differences).

    Args:
        fun: the batched function.
        x: the point(s), shape (..., n).
        complex_step: complex-step differentiation (exact); False for central differences.

    Returns:
        The Jacobian(s), shape (..., m, n).
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    eye = np.eye(n)
    if complex_step:
        xp = x[..., None, :] + (1j * CS_STEP) * eye          # (..., n, n): row j perturbs x_j
        return np.swapaxes(fun(xp).imag / CS_STEP, -1, -2)
    h = FD_STEP * np.maximum(1.0, np.abs(x))[..., None, :] * eye
    xp, xm = x[..., None, :] + h, x[..., None, :] - h
    d = (fun(xp) - fun(xm)) / (2.0 * np.diagonal(h, axis1=-2, axis2=-1)[..., None])
    return np.swapaxes(d, -1, -2)


def directional(fun: Batched, x: np.ndarray, v: np.ndarray, complex_step: bool = True) -> np.ndarray:
    """d/ds fun(x + s v) at s = 0, for batched x, v of shape (..., n)."""
    x = np.asarray(x, dtype=float)
    if complex_step:
        return fun(x + (1j * CS_STEP) * v).imag / CS_STEP
    h = FD_STEP * max(1.0, float(np.max(np.abs(x))))
    return (fun(x + h * v) - fun(x - h * v)) / (2.0 * h)
