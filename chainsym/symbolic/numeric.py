"""Numerical checks of symbolic identities at random points (the independent route)."""

from __future__ import annotations

from typing import Iterable, Mapping, Sequence

import numpy as np
import sympy as sp


def max_abs_at_random(expr: sp.Expr | sp.MatrixBase, symbols: Sequence[sp.Symbol],
                      fixed: Mapping[sp.Symbol, float] | None = None, samples: int = 24,
                      seed: int = 0, box: float = 1.5) -> float:
    """max |expr| over random points: the free symbols not in ``fixed`` drawn from
    [-box, box]. Returns inf if the expression is not finite at some point."""
    fixed = dict(fixed or {})
    mat = sp.Matrix(expr) if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    free = sorted((mat.free_symbols - set(fixed)) | set(symbols) - set(fixed), key=str)
    fn = sp.lambdify(free + list(fixed), mat, modules="numpy")
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(samples):
        vals = list(rng.uniform(-box, box, len(free))) + list(fixed.values())
        with np.errstate(all="ignore"):
            out = np.asarray(fn(*vals), dtype=float)
        if not np.all(np.isfinite(out)):
            return float("inf")
        worst = max(worst, float(np.max(np.abs(out))) if out.size else 0.0)
    return worst


def is_zero(expr, symbols: Iterable[sp.Symbol] = (), fixed=None, tol: float = 1e-9,
            seed: int = 0) -> bool:
    return max_abs_at_random(expr, list(symbols), fixed, seed=seed) <= tol


def simplify_quick(e: sp.Expr) -> sp.Expr:
    """A cheap simplification good for display: trigsimp on small expressions only."""
    e = sp.expand(e)
    if sp.count_ops(e) <= 200:
        try:
            return sp.trigsimp(sp.factor_terms(e))
        except Exception:  # trigsimp can fail on exotic trees; the expanded form is exact
            return e
    return e


def simplify_matrix(m: sp.MatrixBase) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(m.applyfunc(simplify_quick))
