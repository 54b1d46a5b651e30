"""Complex-step safe helpers and a tiny restricted compiler for the spec's expression
strings (spec strings -> closures over NumPy; never eval/exec)."""

from __future__ import annotations

import ast
import math
import operator
from typing import Callable

import numpy as np


COMPLEX_STEP = 1e-30


def cabs(a):
    """|a| that is complex-step compatible: a * sign(Re a) (equals abs for real input)."""
    a = np.asarray(a)
    if np.iscomplexobj(a):
        return np.where(a.real >= 0, a, -a)
    return np.abs(a)


def _csign(a):
    return np.sign(np.real(a))


_FUNCS: dict[str, Callable] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "tanh": np.tanh, "Abs": cabs, "sign": _csign, "atan2": np.arctan2,
}
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow}
_UNOPS = {ast.USub: operator.neg, ast.UAdd: operator.pos}


def compile_expr(text, names) -> Callable[[dict], object]:
    """Compile a spec expression (string or number) into a function of an environment dict.

    Only numbers, + - * / **, parentheses, the given names, pi and the whitelisted functions
    are accepted; anything else raises ValueError.
    """
    if isinstance(text, bool):
        raise ValueError(f"boolean is not an expression: {text!r}")
    if isinstance(text, (int, float)):
        value = float(text)
        return lambda env: value
    if not isinstance(text, str):
        raise ValueError(f"expression must be a string or number, got {type(text).__name__}")
    allowed = set(names)
    tree = ast.parse(text, mode="eval")

    def build(node):
        if isinstance(node, ast.Expression):
            return build(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ValueError(f"bad constant {node.value!r} in {text!r}")
            value = float(node.value)
            return lambda env: value
        if isinstance(node, ast.Name):
            if node.id == "pi":
                return lambda env: math.pi
            if node.id not in allowed or node.id.startswith("_"):
                raise ValueError(f"unknown name {node.id!r} in {text!r}")
            key = node.id
            return lambda env: env[key]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            op, lhs, rhs = _BINOPS[type(node.op)], build(node.left), build(node.right)
            return lambda env: op(lhs(env), rhs(env))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
            op, arg = _UNOPS[type(node.op)], build(node.operand)
            return lambda env: op(arg(env))
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in _FUNCS and not node.keywords):
            fn, args = _FUNCS[node.func.id], [build(a) for a in node.args]
            return lambda env: fn(*[a(env) for a in args])
        raise ValueError(f"unsupported syntax {type(node).__name__} in {text!r}")

    return build(tree)
