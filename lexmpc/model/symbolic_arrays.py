"""A plugin's numpy equations evaluated on CasADi symbols: the equations are written once.

Plugin code is numpy code: ufuncs (``np.sin``), arithmetic, ``np.zeros(..., dtype=np.result_type(q,
float))`` with item assignment, ``einsum``, ``stack``. Given an object array whose entries are CasADi
SX scalars, the same code builds SX expressions: numpy applies each ufunc to every entry (CasADi's
scalars implement them) and ``result_type(object, float)`` is ``object``. :func:`evaluate` calls a
numpy function that way and turns its result into an SX matrix, so the compiled model numerics
(lexmpc/model/compiled.py) and the IPOPT reference need no hand-written twin. Code that leaves numpy
(``np.linalg``, a C++ library such as Pinocchio, ``float()`` of an entry) raises here; such a system
or output keeps the numpy path (the callers catch the error and say why).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

from ..exceptions import MissingExtraError


def require_casadi(extra: str = "fast", what: str = "compiled model numerics") -> Any:
    """The casadi module, or a :class:`MissingExtraError` naming the extra ``extra`` that brings it."""
    try:
        import casadi
    except ImportError:                    # pragma: no cover - exercised where casadi is missing
        raise MissingExtraError("casadi", extra, what) from None
    return casadi


class Scalar:
    """One SX scalar as numpy sees an object: arithmetic, and the ufuncs numpy calls on objects.

    CasADi's own SX declares ``__array_function__``, which makes ``np.stack`` of SX scalars fail;
    this thin wrapper declares none, so numpy builds object arrays of it like of any Python number.
    numpy applies a ufunc (``np.sin``) to an object by calling its method of the same name; the
    methods are those of :data:`UFUNCS`.
    """

    __slots__ = ("sx",)

    def __init__(self, sx: Any):
        self.sx = sx

    @staticmethod
    def _sx(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            if v.ndim:
                return NotImplemented          # numpy broadcasts the operation over the array
            v = v.item()
        return v.sx if isinstance(v, Scalar) else v

    def _op(self, o: Any, f: Callable) -> Any:
        other = Scalar._sx(o)
        return NotImplemented if other is NotImplemented else Scalar(f(self.sx, other))

    def __add__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: a + b)

    def __radd__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: b + a)

    def __sub__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: a - b)

    def __rsub__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: b - a)

    def __mul__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: a * b)

    def __rmul__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: b * a)

    def __truediv__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: a / b)

    def __rtruediv__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: b / a)

    def __pow__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: a**b)

    def __rpow__(self, o: Any) -> Any:
        return self._op(o, lambda a, b: b**a)

    def __neg__(self) -> Scalar:
        return Scalar(-self.sx)

    def __pos__(self) -> Scalar:
        return self

    def __abs__(self) -> Scalar:
        return Scalar(require_casadi().fabs(self.sx))

    def __float__(self) -> float:
        raise TypeError("a symbolic value has no float (the code leaves numpy's arithmetic)")

    def __bool__(self) -> bool:
        raise TypeError("a symbolic value has no truth value (the code branches on the state)")


#: numpy ufunc name -> CasADi function name (unary), given to :class:`Scalar` as methods
UFUNCS = {"sin": "sin", "cos": "cos", "tan": "tan", "arcsin": "asin", "arccos": "acos", "arctan": "atan",
          "sinh": "sinh", "cosh": "cosh", "tanh": "tanh", "exp": "exp", "log": "log", "sqrt": "sqrt"}


def _unary(casadi_name: str) -> Callable:
    def method(self: Scalar) -> Scalar:
        return Scalar(getattr(require_casadi(), casadi_name)(self.sx))
    method.__name__ = casadi_name
    return method


for _name, _casadi in UFUNCS.items():
    setattr(Scalar, _name, _unary(_casadi))
Scalar.square = lambda self: Scalar(self.sx * self.sx)                       # type: ignore[attr-defined]
Scalar.conjugate = lambda self: self                                         # type: ignore[attr-defined]
Scalar.arctan2 = lambda self, o: self._op(o, lambda a, b: require_casadi().atan2(a, b))  # type: ignore[attr-defined]


def mechanical_xdot(M: Any, bias: Any, dq: Any, u: Any) -> Any:
    """Xdot = (dq, M^-1 (u - bias)) (52)-(53) from symbolic M(q) (n x n) and bias = C(q, dq) dq + G(q) (n)."""
    ca = require_casadi()
    return ca.vertcat(dq, ca.solve(M, u - bias))


def as_objects(sym: Any) -> np.ndarray:
    """The entries of an SX column vector as a 1-D object array of :class:`Scalar` (what numpy code indexes)."""
    out = np.empty(sym.shape[0], dtype=object)
    for i in range(sym.shape[0]):
        out[i] = Scalar(sym[i])
    return out


def to_sx(value: Any) -> Any:
    """An SX matrix from a numpy result of scalars, SX entries or both (0-D, 1-D column or 2-D)."""
    ca = require_casadi()
    arr = np.asarray(value, dtype=object)

    def entry(v: Any) -> Any:
        if isinstance(v, Scalar):
            return v.sx
        if isinstance(v, ca.SX):
            return v
        return ca.SX(float(v))

    if arr.ndim == 0:
        return entry(arr.item())
    if arr.ndim == 1:
        return ca.vertcat(*[entry(v) for v in arr])
    if arr.ndim == 2:
        return ca.vertcat(*[ca.horzcat(*[entry(v) for v in row]) for row in arr])
    raise ValueError(f"expected a scalar, vector or matrix, got shape {arr.shape}")


def evaluate(fn: Callable, *symbols: Any) -> Any:
    """``fn`` (numpy code) on SX column vectors, each passed as an object array; the result as SX."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # numpy's warnings on object arithmetic say nothing here
        out = fn(*[as_objects(s) for s in symbols])
    return to_sx(out)


def agreement(symbolic: Any, numeric: Callable, sizes: list[int], seed: int = 0, points: int = 3) -> float:
    """Largest relative difference between an SX function of inputs of ``sizes`` and its numpy
    original at a few random points in [-1, 1]: a symbolic evaluation that silently went wrong (a
    library that turned a symbol into a float, say) is caught before it is used.
    """
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(points):
        args = [rng.uniform(-1.0, 1.0, k) for k in sizes]
        a = np.asarray(symbolic(*args), dtype=float).ravel()
        b = np.asarray(numeric(*args), dtype=float).ravel()
        if a.shape != b.shape or not np.all(np.isfinite(a)):
            return float("inf")
        worst = max(worst, float(np.max(np.abs(a - b), initial=0.0) / (1.0 + np.max(np.abs(b), initial=0.0))))
    return worst


#: a symbolic form must reproduce the numpy code to this relative accuracy at random points
AGREEMENT_TOL = 1e-9
