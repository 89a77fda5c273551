"""The expression language of a model specification: a number, or an arithmetic expression in the
condition columns (``moisture``, ...) and the free coefficients, with ``+ - * / **``, ``min max abs
sqrt exp log tanh`` and ``interp(x, [xs], [ys])``; nothing else is parsed (no names outside the
environment, no attributes, no calls but these).
"""

from __future__ import annotations

import ast
import math
from typing import Any

import numpy as np

from warpdem.errors import InputError

__all__ = ["Expression"]

_FUNCS = {
    "min": min,
    "max": max,
    "abs": abs,
    "sqrt": math.sqrt,
    "exp": math.exp,
    "log": math.log,
    "tanh": math.tanh,
    "interp": lambda x, xs, ys: float(np.interp(x, xs, ys)),
}
_BINOPS = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
}


class Expression:
    """A number, or an arithmetic expression in conditions and free coefficients (see the module
    docstring); parsed once, evaluated without ``eval``."""

    def __init__(self, source: Any, where: str):
        self.where = where
        if isinstance(source, bool) or not isinstance(source, (int, float, str)):
            raise InputError(
                f"{where} = {source!r} is not allowed: expected a number or an expression string"
            )
        self.source = source
        if isinstance(source, str):
            try:
                self._tree = ast.parse(source, mode="eval").body
            except SyntaxError as exc:
                raise InputError(f"{where} = {source!r} is not a valid expression: {exc.msg}") from None
            self.names = sorted(self._names(self._tree))
        else:
            self._tree = None
            self.names = []

    def _names(self, node) -> set[str]:
        if isinstance(node, ast.Name):
            return {node.id}
        if isinstance(node, ast.Call):
            if not isinstance(node.func, ast.Name) or node.func.id not in _FUNCS or node.keywords:
                raise InputError(
                    f"{self.where} = {self.source!r}: only the functions {sorted(_FUNCS)} may be called"
                )
            return set().union(*(self._names(a) for a in node.args)) if node.args else set()
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            return self._names(node.left) | self._names(node.right)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            return self._names(node.operand)
        if isinstance(node, ast.List):
            return set().union(*(self._names(e) for e in node.elts)) if node.elts else set()
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)):
            return set()
        raise InputError(
            f"{self.where} = {self.source!r}: {ast.unparse(node)!r} is not allowed "
            "(numbers, names, + - * / **, lists and the listed functions only)"
        )

    def __call__(self, env: dict[str, float]) -> float:
        if self._tree is None:
            return float(self.source)
        try:
            return float(self._eval(self._tree, env))
        except KeyError as exc:
            raise InputError(
                f"{self.where} = {self.source!r} uses {exc.args[0]!r}, which is neither a condition of "
                f"the measurements nor a free coefficient (known: {sorted(env)})"
            ) from None
        except (ValueError, ZeroDivisionError, OverflowError, TypeError) as exc:
            raise InputError(f"{self.where} = {self.source!r} cannot be evaluated at {env}: {exc}") from None

    def _eval(self, node, env):
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.Name):
            value = env[node.id]
            if isinstance(value, float) and math.isnan(value):
                raise ValueError(f"{node.id} is not given for this condition")
            return value
        if isinstance(node, ast.BinOp):
            return _BINOPS[type(node.op)](self._eval(node.left, env), self._eval(node.right, env))
        if isinstance(node, ast.UnaryOp):
            v = self._eval(node.operand, env)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.List):
            return [self._eval(e, env) for e in node.elts]
        return _FUNCS[node.func.id](*(self._eval(a, env) for a in node.args))

    def to_toml(self):
        return self.source
