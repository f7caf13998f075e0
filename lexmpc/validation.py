"""Small input checks shared by the spec, the controllers, the simulator and the CLI.

Each raises :class:`SpecError` naming the field; numbers are numbers (a boolean or a text is not),
and nothing that overflows a float gets through.
"""

from __future__ import annotations

from numbers import Real
from typing import Any

import numpy as np

from .exceptions import SpecError

#: the largest whole number kept exactly by a float
MAX_WHOLE = 2**53


def _is_number(value: Any) -> bool:
    return isinstance(value, (Real, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _has_bool(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype == bool or (value.dtype == object and any(_has_bool(v) for v in value.ravel()))
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    return False


def float_array(field: str, value: Any, what: str = "numbers") -> np.ndarray:
    """``value`` as a float array; booleans, texts and ragged or overflowing values are refused."""
    if isinstance(value, (str, bytes)) or _has_bool(value):
        raise SpecError(field, f"expected {what}, got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except OverflowError:
        raise SpecError(field, "a number is too large for a floating-point number") from None
    except (TypeError, ValueError):
        raise SpecError(field, f"expected {what}, got {value!r}") from None


def number(field: str, value: Any) -> float:
    """Return ``value`` as a finite float."""
    if not _is_number(value):
        raise SpecError(field, f"expected a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:
        raise SpecError(field, "is too large for a floating-point number") from None
    if not np.isfinite(v):
        raise SpecError(field, f"must be finite, got {value!r}")
    return v


def finite_vector(field: str, value: Any, size: int | None = None, min_size: int = 0) -> np.ndarray:
    """Return ``value`` as a finite float vector, of length ``size`` if given (at least ``min_size``)."""
    arr = float_array(field, value, "a vector of numbers")
    if arr.ndim == 0:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        raise SpecError(field, f"expected a vector, got an array of shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise SpecError(field, f"expected {size} entries, got {arr.shape[0]}")
    if arr.shape[0] < min_size:
        raise SpecError(field, f"expected at least {min_size} entries, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise SpecError(field, f"entries must be finite, got {arr.tolist()}")
    return arr


def positive(field: str, value: Any, allow_zero: bool = False) -> float:
    """Return ``value`` as a float, checking it is a finite number > 0 (or >= 0)."""
    v = number(field, value)
    if not (v >= 0 if allow_zero else v > 0):
        raise SpecError(field, f"must be {'>= 0' if allow_zero else '> 0'} and finite, got {value!r}")
    return v


def spd_matrix(field: str, value: Any, size: int) -> np.ndarray:
    """Return ``value`` as a symmetric positive definite (size x size) matrix."""
    arr = float_array(field, value, f"a {size}x{size} matrix")
    if arr.shape != (size, size):
        raise SpecError(field, f"expected shape ({size}, {size}), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T, atol=1e-12):
        raise SpecError(field, "must be finite and symmetric")
    if np.linalg.eigvalsh(arr).min() <= 0:
        raise SpecError(field, "must be positive definite")
    return arr


def whole_number(field: str, value: Any, minimum: int = 1, maximum: int = MAX_WHOLE) -> int:
    """Return ``value`` as an int, checking it is a whole number in [minimum, maximum] (``3.0`` is 3)."""
    ok = False
    if _is_number(value):
        try:
            v = float(value)
            ok = bool(np.isfinite(v)) and v == int(v) and minimum <= int(v) <= maximum
        except (OverflowError, ValueError):
            ok = False
    if not ok:
        bound = f">= {minimum}" + (f" and <= {maximum}" if maximum < MAX_WHOLE else "")
        raise SpecError(field, f"must be a whole number {bound}, got {value!r}")
    return int(value)


def instance(field: str, value: Any, cls: type, what: str) -> Any:
    """Return ``value`` if it is a ``cls``; a SpecError says what was expected otherwise."""
    if not isinstance(value, cls):
        raise SpecError(field, f"expected {what}, got {type(value).__name__}")
    return value
