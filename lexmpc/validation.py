"""Small input checks shared by the spec, the simulator and the CLI (all raise :class:`SpecError`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .exceptions import SpecError


def finite_vector(field: str, value: Any, size: int | None = None) -> np.ndarray:
    """Return ``value`` as a float vector, checking it is finite and (optionally) of length ``size``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SpecError(field, f"expected a vector of numbers, got {value!r}") from None
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise SpecError(field, f"expected a vector, got an array of shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise SpecError(field, f"expected {size} entries, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise SpecError(field, f"entries must be finite, got {arr.tolist()}")
    return arr


def positive(field: str, value: Any, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, checking it is finite and > 0 (or >= 0)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SpecError(field, f"expected a number, got {value!r}") from None
    ok = np.isfinite(v) and (v >= 0 if allow_zero else v > 0)
    if not ok:
        raise SpecError(field, f"must be {'>= 0' if allow_zero else '> 0'} and finite, got {value!r}")
    return v


def spd_matrix(field: str, value: Any, size: int) -> np.ndarray:
    """Return ``value`` as a symmetric positive definite (size x size) matrix."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SpecError(field, f"expected a {size}x{size} matrix, got {value!r}") from None
    if arr.shape != (size, size):
        raise SpecError(field, f"expected shape ({size}, {size}), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T, atol=1e-12):
        raise SpecError(field, "must be finite and symmetric")
    if np.linalg.eigvalsh(arr).min() <= 0:
        raise SpecError(field, "must be positive definite")
    return arr


def whole_number(field: str, value: Any, minimum: int = 1) -> int:
    """Return ``value`` as an int, checking it is a whole number >= ``minimum`` (``3.0`` is 3)."""
    try:
        ok = not isinstance(value, bool) and float(value) == int(value) and int(value) >= minimum
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise SpecError(field, f"must be a whole number >= {minimum}, got {value!r}")
    return int(value)
