"""Numerical checks of symbolic identities at random points (the independent route).

Expressions are evaluated through ``lambdify`` (SymPy's printer, then Python's compiler);
an expression too large for either (Python raises ``RecursionError`` compiling a sum of a
few thousand terms) is evaluated by ``tree_function``, an iterative walk of the expression
tree over NumPy arrays instead. Simplification is bounded by the budgets of ``budget``.
"""

from __future__ import annotations

from typing import Callable, Iterable, Mapping, Sequence

import numpy as np
import sympy as sp

from ..model.evaluate import tree_function

from ..model.budget import expansion_estimate

#: ``simplify_quick`` leaves an expression as it is when expanding it would give more terms
#: or nodes than this (the estimate of ``budget.expansion_estimate``).
SIMPLIFY_MAX_TERMS = 2000
SIMPLIFY_MAX_NODES = 50_000
#: ... and reduces modulo sin^2 + cos^2 = 1 only with at most this many distinct angles
#: (a Groebner basis computation, in two variables per angle).
SIMPLIFY_MAX_ANGLES = 8

def numpy_function(args: Sequence[sp.Symbol], expr) -> Callable[..., np.ndarray]:
    """``lambdify(args, expr, "numpy")``, or ``tree_function`` when the expression is too
    large for SymPy's printer or Python's compiler (``RecursionError``, ``MemoryError``)."""
    try:
        return sp.lambdify(list(args), expr, modules="numpy")
    except (RecursionError, MemoryError):
        return tree_function(list(args), expr)


#: Relative tolerance of the sampled identity checks: a residual r passes where
#: |r| <= REL_TOL * (1 + sum of |terms| of r), the terms evaluated at the same point.
REL_TOL = 1e-9

Domain = Mapping[sp.Symbol, tuple[float, float]]


def _draw(rng, free: Sequence[sp.Symbol], box: float, domain: Domain | None) -> list:
    """One random point: each symbol in [lo, hi] of ``domain`` when bounded there (an
    unbounded side is cut at +-box), else in [-box, box]."""
    out = []
    for s in free:
        lo, hi = (domain or {}).get(s, (-box, box))
        lo = max(lo, -box) if hi > -box else lo
        hi = min(hi, box) if lo < box else hi
        out.append(np.float64(rng.uniform(lo, hi)))
    return out


def _points(mat: sp.Matrix, symbols, fixed):
    """The fixed values and the free symbols to draw, sorted by name."""
    fixed = dict(fixed or {})
    free = sorted((mat.free_symbols - set(fixed)) | set(symbols) - set(fixed), key=str)
    return fixed, free


def max_abs_at_random(expr: sp.Expr | sp.MatrixBase, symbols: Sequence[sp.Symbol],
                      fixed: Mapping[sp.Symbol, float] | None = None, samples: int = 24,
                      seed: int = 0, box: float = 1.5, domain: Domain | None = None) -> float:
    """max |expr| over random points: the free symbols not in ``fixed`` drawn from
    ``domain`` (per symbol [lo, hi]) or [-box, box]. Returns inf if the expression is not
    finite at some point."""
    return _max_at_random(expr, None, symbols, fixed, samples, seed, box, domain)[0]


def max_rel_at_random(expr: sp.Expr | sp.MatrixBase, symbols: Sequence[sp.Symbol],
                      fixed: Mapping[sp.Symbol, float] | None = None, samples: int = 24,
                      seed: int = 0, box: float = 1.5, domain: Domain | None = None
                      ) -> tuple[float, float, dict]:
    """The scale-aware check of an identity expr == 0: (max |r| / (1 + sum |terms of r|),
    max |r|, the worst point), the terms (the summands of each entry, as written) evaluated
    at the same random points. A residual that only reflects the rounding of large terms
    that cancel gives a ratio near 1e-16; inf when expr is not finite somewhere."""
    mat = sp.Matrix(expr) if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    scale = mat.applyfunc(lambda e: sum((sp.Abs(a) for a in sp.Add.make_args(e)), sp.S(0)))
    ratio, worst, point = _max_at_random(mat, scale, symbols, fixed, samples, seed, box,
                                         domain)
    return ratio, worst, point


def _max_at_random(expr, scale, symbols, fixed, samples, seed, box, domain):
    mat = sp.Matrix(expr) if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    fixed, free = _points(mat, symbols, fixed)
    fn = numpy_function(free + list(fixed), mat)
    fs = numpy_function(free + list(fixed), scale) if scale is not None else None
    rng = np.random.default_rng(seed)
    worst = ratio = 0.0
    point: dict = {}
    for _ in range(samples):
        # NumPy scalars throughout: a division by a zero parameter gives inf, not an exception
        vals = _draw(rng, free, box, domain) + [np.float64(v) for v in fixed.values()]
        try:
            with np.errstate(all="ignore"):
                out = np.abs(np.asarray(fn(*vals), dtype=float))
                sc = np.asarray(fs(*vals), dtype=float) if fs is not None else None
        except (ZeroDivisionError, OverflowError, ValueError, RecursionError):
            return float("inf"), float("inf"), dict(zip(free, vals))
        if not np.all(np.isfinite(out)) or (sc is not None and not np.all(np.isfinite(sc))):
            return float("inf"), float("inf"), dict(zip(free, vals))
        if not out.size:
            continue
        r = float(np.max(out / (1.0 + sc))) if sc is not None else float(np.max(out))
        if r > ratio:
            ratio, point = r, dict(zip(free, vals))
        worst = max(worst, float(np.max(out)))
    return ratio, worst, point


def is_zero(expr, symbols: Iterable[sp.Symbol] = (), fixed=None, tol: float = 1e-9,
            seed: int = 0, domain: Domain | None = None) -> bool:
    """expr == 0: symbolically (``symbolic_zero``) or at random points within the relative
    tolerance ``tol`` (of ``max_rel_at_random``)."""
    if symbolic_zero(expr):
        return True
    return max_rel_at_random(expr, list(symbols), fixed, seed=seed, domain=domain)[0] <= tol


#: tan, sec, csc, cot written with sin and cos (so that the reduction modulo
#: sin^2 + cos^2 = 1 of ``simplify_quick`` sees every trigonometric identity)
def to_sincos(e):
    """``e`` with tan, cot, sec, csc replaced by quotients of sin and cos."""
    rep = {}
    for f, g in ((sp.tan, lambda a: sp.sin(a) / sp.cos(a)),
                 (sp.cot, lambda a: sp.cos(a) / sp.sin(a)),
                 (sp.sec, lambda a: 1 / sp.cos(a)), (sp.csc, lambda a: 1 / sp.sin(a))):
        for atom in e.atoms(f):
            rep[atom] = g(atom.args[0])
    return e.xreplace(rep) if rep else e


def symbolic_zero(expr) -> bool:
    """True when ``expr`` (an expression or matrix) simplifies to zero under the bounded
    rewriting of ``simplify_quick`` after ``to_sincos``; False when it does not or the
    budgets stop it (the numerical check decides then)."""
    mat = sp.Matrix(expr) if isinstance(expr, sp.MatrixBase) else sp.Matrix([expr])
    for e in mat:
        e = sp.sympify(e)
        if e == 0:
            continue
        try:
            if simplify_quick(to_sincos(e)) != 0:
                return False
        except (RecursionError, MemoryError):
            return False
    return True


def simplify_quick(e: sp.Expr) -> sp.Expr:
    """A deterministic, bounded simplification for display and emission.

    Trigonometric terms are expanded (sin 2b -> 2 sin b cos b), each sin(a), cos(a) pair is
    replaced by polynomial variables, and numerator and denominator are reduced modulo
    s^2 + c^2 - 1 (one relation per argument: a Groebner basis, so the remainder is
    canonical). SymPy's trigsimp is avoided here: its running time depends on hash order
    and can explode on innocent inputs.

    The cheaper route: an expression whose expansion is estimated at more than
    ``SIMPLIFY_MAX_TERMS`` terms or ``SIMPLIFY_MAX_NODES`` nodes is returned unchanged (it is
    still correct, only not simplified)."""
    e = sp.sympify(e)
    if not isinstance(e, sp.Expr) or e.is_number:
        return e
    terms, nodes = expansion_estimate(e)
    if terms > SIMPLIFY_MAX_TERMS or nodes > SIMPLIFY_MAX_NODES:
        return e
    try:
        e = sp.expand(sp.expand_trig(e))
        if sp.count_ops(e) > 4000:
            return e
        trig = sorted({a.args[0] for a in e.atoms(sp.sin, sp.cos)}, key=sp.default_sort_key)
        if len(trig) > SIMPLIFY_MAX_ANGLES:
            return e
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
            TypeError, ZeroDivisionError, RecursionError):
        return e


def simplify_matrix(m: sp.MatrixBase) -> sp.ImmutableMatrix:
    return sp.ImmutableMatrix(m.applyfunc(simplify_quick))
