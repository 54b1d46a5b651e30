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
        # NumPy scalars throughout: a division by a zero parameter gives inf, not an exception
        vals = list(rng.uniform(-box, box, len(free))) + [np.float64(v) for v in fixed.values()]
        try:
            with np.errstate(all="ignore"):
                out = np.asarray(fn(*vals), dtype=float)
        except (ZeroDivisionError, OverflowError, ValueError):
            return float("inf")
        if not np.all(np.isfinite(out)):
            return float("inf")
        worst = max(worst, float(np.max(np.abs(out))) if out.size else 0.0)
    return worst


def is_zero(expr, symbols: Iterable[sp.Symbol] = (), fixed=None, tol: float = 1e-9,
            seed: int = 0) -> bool:
    return max_abs_at_random(expr, list(symbols), fixed, seed=seed) <= tol


def simplify_quick(e: sp.Expr) -> sp.Expr:
    """A deterministic, bounded simplification for display and emission.

    Trigonometric terms are expanded (sin 2b -> 2 sin b cos b), each sin(a), cos(a) pair is
    replaced by polynomial variables, and numerator and denominator are reduced modulo
    s^2 + c^2 - 1 (one relation per argument: a Groebner basis, so the remainder is
    canonical). SymPy's trigsimp is avoided here: its running time depends on hash order
    and can explode on innocent inputs."""
    e = sp.sympify(e)
    if not isinstance(e, sp.Expr) or e.is_number:
        return e
    try:
        e = sp.expand(sp.expand_trig(e))
        if sp.count_ops(e) > 4000:
            return e
        trig = sorted({a.args[0] for a in e.atoms(sp.sin, sp.cos)}, key=sp.default_sort_key)
        if not trig:
            return sp.factor_terms(sp.cancel(e)) if sp.count_ops(e) <= 400 else e
        fwd, back, rel, gens = {}, {}, [], []
        for k, a in enumerate(trig):
            S, C = sp.Dummy(f"s{k}"), sp.Dummy(f"c{k}")
            fwd[sp.sin(a)], fwd[sp.cos(a)] = S, C
            back[S], back[C] = sp.sin(a), sp.cos(a)
            rel.append(S ** 2 + C ** 2 - 1)
            gens += [S, C]
        num, den = sp.fraction(sp.together(e.xreplace(fwd)))
        num = sp.reduced(sp.expand(num), rel, *gens)[1] if num.free_symbols & set(gens) else num
        den = sp.reduced(sp.expand(den), rel, *gens)[1] if den.free_symbols & set(gens) else den
        out = (num / den).xreplace(back)
        return sp.factor_terms(out)
    except (sp.PolynomialError, sp.GeneratorsNeeded, NotImplementedError, ValueError,
            TypeError, ZeroDivisionError):
        return e


def simplify_matrix(m: sp.MatrixBase) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(m.applyfunc(simplify_quick))
