"""Numeric evaluation of SymPy expressions over NumPy arrays by walking the tree: no code
is generated, nothing recurses (an expression too deep for Python's compiler evaluates
too). Used by the loader's physical checks and by the derivation's sampled checks.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import sympy as sp

from .functions import BY_SYMPY

#: the functions of model/functions.py, and the reciprocal trigonometric functions SymPy's
#: rewriting may introduce
_TREE_FUNCS: dict[type, Callable[..., np.ndarray]] = {
    **{cls: f.numpy for cls, f in BY_SYMPY.items()},
    sp.sec: lambda v: 1 / np.cos(v), sp.csc: lambda v: 1 / np.sin(v),
    sp.cot: lambda v: 1 / np.tan(v),
}


class Unsupported(ValueError):
    """``tree_function`` met a node it cannot evaluate."""


def tree_function(args: Sequence[sp.Symbol], expr) -> Callable[..., np.ndarray]:
    """``expr`` (an expression or a matrix) as a function of ``args`` over NumPy values,
    evaluated by an iterative post-order walk with one evaluation per distinct subtree (no
    code is generated, no recursion). Raises ``Unsupported`` on calling for a node outside
    the spec language's functions."""
    mat = sp.Matrix(expr) if isinstance(expr, sp.MatrixBase) else None
    roots = list(mat) if mat is not None else [sp.sympify(expr)]
    shape = mat.shape if mat is not None else None

    def fn(*values):
        env: dict[sp.Basic, np.ndarray] = dict(zip(args, (np.asarray(v, dtype=float)
                                                           for v in values)))
        memo: dict[sp.Basic, np.ndarray] = {}
        for root in roots:
            stack = [(root, False)]
            while stack:
                node, ready = stack.pop()
                if node in memo:
                    continue
                if node in env:
                    memo[node] = env[node]
                    continue
                if not ready and node.args:
                    stack.append((node, True))
                    stack.extend((a, False) for a in node.args if a not in memo)
                    continue
                memo[node] = _tree_node(node, [memo[a] for a in node.args])
        out = np.broadcast_arrays(*(memo[r] for r in roots))
        if shape is None:
            return out[0]
        return np.stack(out).reshape(shape + out[0].shape)

    return fn


def _tree_node(node: sp.Basic, vals: list) -> np.ndarray:
    if node.is_Number:
        if node is sp.nan or node.is_infinite:
            return np.float64(np.nan)
        return np.float64(float(node))
    if node is sp.pi:
        return np.float64(np.pi)
    if node is sp.E:
        return np.float64(np.e)
    if node.is_Symbol:
        raise Unsupported(f"no value for {node}")
    if node.is_Add:
        return sum(vals[1:], vals[0])
    if node.is_Mul:
        out = vals[0]
        for v in vals[1:]:
            out = out * v
        return out
    if node.is_Pow:
        return np.power(vals[0], vals[1])
    func = _TREE_FUNCS.get(type(node))
    if func is None:
        raise Unsupported(type(node).__name__)
    return func(*vals)
