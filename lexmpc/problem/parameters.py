"""Named parameters of a problem and its scenario, overridable by key (``--set KEY=VALUE``).

A problem declares its defaults once; an override must name a declared key and match the default's
shape (a number for a number or a derived ``None``, a list of the same length, a table of the same
width). Values are parsed from text as Python literals, with ``pi`` and arithmetic allowed
(``q0=[0, pi/6, pi/3]``).
"""

from __future__ import annotations

import ast
import math
import operator
from collections.abc import Iterable, KeysView
from typing import Any

import numpy as np

from ..exceptions import SpecError, UnknownNameError

_OPS: dict[type, Any] = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
                         ast.Div: operator.truediv, ast.Pow: operator.pow, ast.USub: operator.neg,
                         ast.UAdd: operator.pos}
_NAMES = {"pi": math.pi, "inf": math.inf, "e": math.e}


def parse_value(text: str, field: str) -> Any:
    """Parse a literal such as ``3``, ``[0, pi/6, pi/3]`` or ``[[0, 0.5], [10, -0.5]]``.

    Args:
        text: the text after ``KEY=``.
        field: the key, for error messages.

    Returns:
        A number or a (nested) list of numbers.
    """

    def ev(node: ast.AST) -> Any:
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            return node.value
        if isinstance(node, ast.Name) and node.id in _NAMES:
            return _NAMES[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.operand))
        if isinstance(node, (ast.List, ast.Tuple)):
            return [ev(e) for e in node.elts]
        raise ValueError
    try:
        return ev(ast.parse(text.strip(), mode="eval"))
    except (SyntaxError, ValueError, TypeError, ZeroDivisionError):
        raise SpecError(field, f"cannot read {text!r}: expected a number or a [list] of numbers (pi allowed)") from None


def _check_like(field: str, default: Any, value: Any) -> Any:
    """Return ``value`` checked against the shape of ``default``."""
    if default is None or isinstance(default, (int, float)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            raise SpecError(field, f"expected a number, got {value!r}")
        return float(value)
    ref = np.asarray(default, dtype=float)
    if ref.ndim == 1 and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * ref.shape[0]                 # a scalar fills a vector (u_max=20)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SpecError(field, f"expected numbers shaped like {np.asarray(default).tolist()}, got {value!r}") from None
    if ref.ndim == 2 and arr.ndim == 2 and arr.shape[1] == ref.shape[1] and arr.shape[0] >= 1:
        pass                                           # a table may have another number of rows
    elif arr.shape != ref.shape:
        raise SpecError(field, f"expected shape {ref.shape}, got {arr.shape}")
    if np.any(np.isnan(arr)):
        raise SpecError(field, "entries must not be NaN")
    return arr.tolist()


class Parameters:
    """An ordered set of named parameters with their defaults, descriptions and overrides.

    Args:
        defaults: {key: default value}; a value of None is derived by the plugin from the others.
        docs: {key: one-line description with units}.
    """

    def __init__(self, defaults: dict, docs: dict | None = None):
        self.defaults = dict(defaults)
        self.docs = docs or {}
        self.values = dict(defaults)
        self.overridden: list[str] = []

    def keys(self) -> KeysView[str]:
        """The declared keys."""
        return self.defaults.keys()

    def __contains__(self, key: object) -> bool:
        return key in self.defaults

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def get(self, key: str, default: Any = None) -> Any:
        """The value of ``key``, or ``default`` when the problem has no such parameter."""
        return self.values.get(key, default)

    def set(self, key: str, value: Any) -> None:
        """Override ``key`` (a value, or text parsed by :func:`parse_value`), checked against its default."""
        if key not in self.defaults:
            raise UnknownNameError("parameter", key, self.defaults)
        if isinstance(value, str):
            value = parse_value(value, key)
        self.values[key] = _check_like(key, self.defaults[key], value)
        if key not in self.overridden:
            self.overridden.append(key)

    def update(self, overrides: dict | Iterable[str]) -> Parameters:
        """Apply ``{key: value}`` or an iterable of ``"KEY=VALUE"`` strings."""
        items = overrides.items() if isinstance(overrides, dict) else (_split(s) for s in overrides)
        for key, value in items:
            self.set(key, value)
        return self

    def as_dict(self) -> dict:
        """The values, JSON-ready lists instead of arrays."""
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.values.items()}


def _split(item: str) -> tuple[str, str]:
    if "=" not in item:
        raise SpecError("--set", f"expected KEY=VALUE, got {item!r}")
    key, value = item.split("=", 1)
    return key.strip(), value
