"""SymPy -> CasADi by walking the expression tree (no string round trip, no eval)."""

from __future__ import annotations

from typing import Mapping

import casadi as ca
import sympy as sp

from ..model.functions import BY_SYMPY

# every one-argument function of the table (log and sqrt are Pow/log nodes, handled above)
_UNARY = {cls: f.casadi for cls, f in BY_SYMPY.items() if f.arity == 1}


class TranslationError(ValueError):
    pass


def to_casadi(expr: sp.Basic, env: Mapping[sp.Symbol, ca.SX], _memo: dict | None = None) -> ca.SX:
    """Translate one SymPy expression; every free symbol must be in ``env``."""
    memo = {} if _memo is None else _memo

    def walk(e: sp.Basic):
        if e in memo:
            return memo[e]
        out = _node(e, walk, env)
        memo[e] = out
        return out

    return walk(sp.sympify(expr) if not isinstance(expr, sp.Basic) else expr)


def _node(e: sp.Basic, walk, env):
    if e.is_Symbol:
        if e not in env:
            raise TranslationError(f"symbol {e} has no value in the emitted function")
        return env[e]
    if e.is_Integer or e.is_Rational or e.is_Float:
        return ca.SX(float(e))
    if e is sp.pi:
        return ca.SX(float(sp.pi))
    if e is sp.E:
        return ca.SX(float(sp.E))
    if e.is_Add:
        terms = [walk(a) for a in e.args]
        out = terms[0]
        for t in terms[1:]:
            out = out + t
        return out
    if (e.is_Mul or e.is_Pow or isinstance(e, sp.tan)) and _has_trig_ratio(e):
        return _trig_product(e, walk)
    if e.is_Mul:
        return _product(e, walk)
    if e.is_Pow:
        return _power(e, walk)
    if isinstance(e, sp.log):
        if len(e.args) != 1:
            return ca.log(walk(e.args[0])) / ca.log(walk(e.args[1]))
        return ca.log(walk(e.args[0]))
    if isinstance(e, sp.atan2):
        return ca.atan2(walk(e.args[0]), walk(e.args[1]))
    if isinstance(e, (sp.sec, sp.csc, sp.cot)):
        base = {sp.sec: ca.cos, sp.csc: ca.sin, sp.cot: ca.tan}[type(e)]
        return 1 / base(walk(e.args[0]))
    if isinstance(e, (sp.Max, sp.Min)):
        fn = ca.fmax if isinstance(e, sp.Max) else ca.fmin
        out = walk(e.args[0])
        for a in e.args[1:]:
            out = fn(out, walk(a))
        return out
    for cls, fn in _UNARY.items():
        if isinstance(e, cls):
            return fn(walk(e.args[0]))
    raise TranslationError(f"no CasADi translation for {type(e).__name__}")


def _factors(e: sp.Basic) -> tuple:
    return e.args if e.is_Mul else (e,)


def _trig_ratio(a: sp.Basic) -> bool:
    """tan(x)^k (k an integer), or sin(x)^k / cos(x)^k with k < 0."""
    b, k = (a.base, a.exp) if a.is_Pow else (a, sp.Integer(1))
    if not k.is_Integer:
        return False
    return isinstance(b, sp.tan) or (isinstance(b, (sp.sin, sp.cos)) and k < 0)


def _has_trig_ratio(e: sp.Basic) -> bool:
    return any(_trig_ratio(a) for a in _factors(e))


def _ipow(x, k: int):
    out = x
    for _ in range(k - 1):
        out = out * x
    return out


def _trig_product(e: sp.Basic, walk):
    """A product with tangents or negative powers of sin/cos (the chained maps of car-like
    robots: tan(phi) / (l cos(theta)^3)) as one quotient: tan x is sin x / cos x, so that it
    shares the sin and cos computed elsewhere instead of calling tan, and every factor of
    the trigonometric denominator (cos x^k by multiplications) is multiplied out before
    one division, where x / a / b divides twice; the other negative integer powers are
    divisions of their own, as in ``_product``. Only products with such factors take this road: the
    others are translated exactly as before."""
    trig: dict[tuple, int] = {}           # (sin|cos, x) -> net exponent
    num, den, tden = [], [], []
    for a in _factors(e):
        b, k = (a.base, a.exp) if a.is_Pow else (a, sp.Integer(1))
        if _trig_ratio(a) or (isinstance(b, (sp.sin, sp.cos)) and k.is_Integer):
            x = b.args[0]
            if isinstance(b, sp.tan):
                trig[(sp.sin, x)] = trig.get((sp.sin, x), 0) + int(k)
                trig[(sp.cos, x)] = trig.get((sp.cos, x), 0) - int(k)
            else:
                trig[(type(b), x)] = trig.get((type(b), x), 0) + int(k)
        elif a.is_Pow and k.is_Integer and k < 0:
            den.append(walk(b) if k == -1 else walk(b) ** int(-k))
        else:
            num.append(walk(a))
    for (cls, x), k in trig.items():
        if k > 0:
            num.append(_ipow(walk(cls(x)), k))
        elif k < 0:
            tden.append(_ipow(walk(cls(x)), -k))
    out = num[0] if num else ca.SX(1.0)
    for t in num[1:]:
        out = out * t
    for t in den:                     # as _product: a division by a constant (l) becomes
        out = out / t                 # a product with its reciprocal in the kernels
    if not tden:
        return out
    d = tden[0]
    for t in tden[1:]:
        d = d * t
    return out / d


def _product(e: sp.Mul, walk):
    """A product with its negative integer powers as divisions (x / y, not x * y^-1)."""
    num, den = [], []
    for a in e.args:
        if a.is_Pow and a.exp.is_Integer and a.exp < 0:
            den.append(walk(a.base) if a.exp == -1 else walk(a.base) ** int(-a.exp))
        else:
            num.append(walk(a))
    out = num[0] if num else ca.SX(1.0)
    for t in num[1:]:
        out = out * t
    for t in den:
        out = out / t
    return out


def _power(e: sp.Pow, walk):
    """A power: square roots, squares as products, other integer powers as constpow."""
    b, p = e.args
    if p == sp.Rational(1, 2):
        return ca.sqrt(walk(b))
    if p == -sp.Rational(1, 2):
        return 1 / ca.sqrt(walk(b))
    if p.is_Integer:
        k = int(p)
        base = walk(b)
        if k == 2:
            return base * base
        if k == -1:
            return 1 / base
        return ca.constpow(base, k) if k > 0 else 1 / ca.constpow(base, -k)
    return walk(b) ** walk(p)


def matrix_to_casadi(m: sp.MatrixBase, env: Mapping[sp.Symbol, ca.SX]) -> ca.SX:
    memo: dict = {}
    rows = [[to_casadi(m[i, j], env, memo) for j in range(m.cols)] for i in range(m.rows)]
    return ca.vertcat(*[ca.horzcat(*r) for r in rows]) if rows else ca.SX(0, 0)
