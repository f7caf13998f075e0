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

import numpy as np

from .errors import SpecError, UnknownNameError

_OPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
        ast.Pow: operator.pow, ast.USub: operator.neg, ast.UAdd: operator.pos}
_NAMES = {"pi": math.pi, "inf": math.inf, "e": math.e}


def parse_value(text: str, field: str):
    """Parse a literal such as ``3``, ``[0, pi/6, pi/3]`` or ``[[0, 0.5], [10, -0.5]]``."""

    def ev(node):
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


def _check_like(field: str, default, value):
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
    """An ordered set of named parameters with their defaults, descriptions and overrides."""

    def __init__(self, defaults: dict, docs: dict | None = None):
        self.defaults = dict(defaults)
        self.docs = docs or {}
        self.values = dict(defaults)
        self.overridden: list[str] = []

    def keys(self):
        return self.defaults.keys()

    def __getitem__(self, key):
        return self.values[key]

    def set(self, key: str, value) -> None:
        if key not in self.defaults:
            raise UnknownNameError("parameter", key, self.defaults)
        if isinstance(value, str):
            value = parse_value(value, key)
        self.values[key] = _check_like(key, self.defaults[key], value)
        if key not in self.overridden:
            self.overridden.append(key)

    def update(self, overrides) -> "Parameters":
        """Apply ``{key: value}`` or an iterable of ``"KEY=VALUE"`` strings."""
        items = overrides.items() if isinstance(overrides, dict) else (_split(s) for s in overrides)
        for key, value in items:
            self.set(key, value)
        return self

    def as_dict(self) -> dict:
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.values.items()}


def _split(item: str):
    if "=" not in item:
        raise SpecError("--set", f"expected KEY=VALUE, got {item!r}")
    key, value = item.split("=", 1)
    return key.strip(), value
