"""The blow-up guards of the spec expression parser (``expr``).

Blow-up guards (SymPy evaluates eagerly, and some evaluations never finish):
* text over 4000 characters or an AST deeper than 100;
* exact constants (literals or intermediate results) over 256 bits, or float literals with a
  decimal exponent beyond +-80;
* numeric exponents that are not fractions p/q with |p/q| <= 64 and q <= 64 (for a numeric
  base the exponent must be rational), and powers whose base constants raised to the
  exponent's constants could make a constant over 256 bits;
* numeric subexpressions of algebraic degree (product of the root orders they contain) over
  16, whose sign SymPy decides with minimal polynomials of that degree;
* numeric subexpressions over 1e80 in magnitude, estimated in floating point without SymPy
  (e.g. trigonometric functions of exp(1e30) would need pi to astronomic precision);
* expressions whose expansion (``expand(expand_trig(e))``, which the derivation applies)
  is estimated at more than 2000 terms or 50,000 nodes (``model.budget``), e.g.
  ``(X + Y + theta + 1)**64`` (47,905 terms) or a sum of ``sin(k*(X + theta))`` for
  k = 1..59.

``Guards`` holds the checks the parser runs on the tree and on every intermediate result; each
refusal is a one-line ``SpecError`` on the expression's YAML path.
"""

from __future__ import annotations

import ast
import math
from typing import Callable

import sympy as sp

from ..errors import SpecError
from ..model.budget import count, expansion_estimate
from ..model.functions import BY_NAME, BY_SYMPY

MAX_TEXT = 4000
MAX_DEPTH = 100
MAX_POW_EXPONENT = 64
MAX_BITS = 256
#: Decimal exponent range of float literals (checked before the exact value is built).
MAX_DECIMAL_EXPONENT = 80
#: Largest algebraic degree of a numeric subexpression (product of its root orders).
MAX_ROOT_DEGREE = 16
#: Largest magnitude of a numeric subexpression.
MAX_MAGNITUDE = 1e80
#: Largest estimated expansion of one expression: terms, and nodes of the expanded tree.
MAX_EXPANDED_TERMS = 2000
MAX_EXPANDED_NODES = 50_000

_FLOAT_BY_NAME: dict[str, Callable[..., float]] = {n: f.scalar for n, f in BY_NAME.items()}
_FLOAT_FUNCS: dict[type, Callable[..., float]] = {c: f.scalar for c, f in BY_SYMPY.items()}


class Guards:
    """The checks of one expression's parse; ``error`` and ``text`` come from the parser."""

    path: str
    line: int | None
    text: str

    def error(self, message: str, hint: str | None = None) -> SpecError:
        raise NotImplementedError

    def _check_expansion(self, result: sp.Expr) -> None:
        """Refuse an expression the derivation could not expand in reasonable time."""
        terms, nodes = expansion_estimate(result)
        if terms > MAX_EXPANDED_TERMS or nodes > MAX_EXPANDED_NODES:
            size = (f"{count(terms)} terms" if terms > MAX_EXPANDED_TERMS
                    else f"{count(nodes)} nodes")
            raise self.error(f"expression {show(self.text)} is too large to derive with: "
                             f"expanded it would have about {size} (at most "
                             f"{MAX_EXPANDED_TERMS:,} terms and {MAX_EXPANDED_NODES:,} nodes)",
                             "write it with lower powers of sums and fewer multiple angles, "
                             "e.g. keep (X + Y)**k for small k only")

    def _check_depth(self, tree: ast.AST) -> None:
        stack = [(tree, 0)]
        while stack:
            node, depth = stack.pop()
            if depth > MAX_DEPTH:
                raise self.error(f"expression is nested deeper than {MAX_DEPTH} levels",
                                 "simplify or split the expression")
            stack.extend((child, depth + 1) for child in ast.iter_child_nodes(node))

    def _check_real(self, result: sp.Expr) -> None:
        """Refuse undefined, infinite or complex values (checked on every intermediate)."""
        if result.has(sp.zoo, sp.nan, sp.oo, sp.S.NegativeInfinity):
            raise self.error(f"expression {show(self.text)} is undefined or infinite",
                             "look for a division by zero or log(0)")
        complex_pow = any(p.base.is_Rational and p.base < 0 and not p.exp.is_integer
                          for p in result.atoms(sp.Pow))
        if result.has(sp.I) or complex_pow:
            raise self.error(f"expression {show(self.text)} is not real",
                             "avoid roots and logarithms of negative numbers")

    def _guard(self, value: sp.Expr) -> sp.Expr:
        """Check an intermediate result: constant sizes, algebraic degree, magnitude."""
        for atom in value.atoms(sp.Rational):
            check_bits(atom, self.path, self.line)
        self._check_degree(root_degree(value))
        self._check_real(value)
        if value.is_number:
            estimate = approx(value)
            if math.isnan(estimate):
                raise self.error(f"expression {show(self.text)} has a constant part that is "
                                 "not a real number", "avoid roots and logarithms of "
                                 "negative numbers")
            self._check_magnitude(estimate)
        return value

    def _pow(self, base: sp.Expr, exponent: sp.Expr) -> sp.Expr:
        """base**exponent, refusing powers that SymPy would blow up on (now or later).

        A numeric exponent must be a fraction p/q with |p/q| <= 64 and q <= 64. SymPy also
        raises the numeric content of a base to the rational parts of an exponent (in
        ``Pow``, ``as_content_primitive``, ``expand``: ``(1e30*x)**N`` and ``1e30**(N + t)``
        both compute 1e30**N), so bits(base constants) * |exponent constants| <= 256.
        """
        if exponent.is_number:
            if not exponent.is_Rational:
                if base.is_number:
                    raise self.error("a power of numeric constants needs a rational "
                                     "exponent", "use exp(...) or a rational exponent")
            elif abs(exponent) > MAX_POW_EXPONENT or exponent.q > MAX_POW_EXPONENT:
                raise self.error(f"exponent {show(str(exponent))} exceeds "
                                 f"{MAX_POW_EXPONENT} in magnitude or has a denominator "
                                 f"over {MAX_POW_EXPONENT}", "use smaller exponents")
        base_bits = max((_bit_size(r) for r in _plain_rationals(base) if abs(r) != 1),
                        default=0)
        if base_bits:
            reach = max((abs(r) for r in _plain_rationals(exponent)), default=0)
            if base_bits * reach > MAX_BITS:
                raise self.error(f"power would build a constant over {MAX_BITS} bits",
                                 "use smaller constants in the base or exponent")
        if base.is_number and exponent.is_Rational:
            self._check_degree(root_degree(base) * exponent.q)
        return sp.Pow(base, exponent)

    def _check_degree(self, degree: int) -> None:
        if degree > MAX_ROOT_DEGREE:
            raise self.error(f"numeric constant combines roots of total order {degree} "
                             f"(more than {MAX_ROOT_DEGREE})",
                             "use fewer roots of constants, or decimal values")

    def _check_exp_arg(self, arg: sp.Expr) -> None:
        """SymPy rewrites exp(c*log(b)) as b**c: apply the power guard to such terms."""
        for term in sp.Add.make_args(arg):
            factors = sp.Mul.make_args(term)
            logs = [f for f in factors if isinstance(f, sp.log)]
            others = [f for f in factors if not isinstance(f, sp.log)]
            if len(logs) != 1 or not all(f.is_number for f in others):
                continue
            reach = abs(approx(sp.Mul(*others))) if others else 1.0
            bits = max((_bit_size(r) for r in _plain_rationals(logs[0].args[0])
                        if abs(r) != 1), default=0)
            if reach > MAX_POW_EXPONENT or bits * reach > MAX_BITS or math.isnan(reach):
                raise self.error(f"exp(c*log(b)) in {show(self.text)} would build a power "
                                 f"b**c beyond the limits", "use smaller constants")

    def _check_magnitude(self, approx: float) -> None:
        if math.isinf(approx) or abs(approx) > MAX_MAGNITUDE:
            raise self.error(f"a constant in {show(self.text)} exceeds {MAX_MAGNITUDE:g} in "
                             "magnitude", "use numbers of ordinary size")


def check_bits(value: sp.Expr, path: str, line: int | None) -> sp.Expr:
    if isinstance(value, sp.Rational) and _bit_size(value) > MAX_BITS:
        raise SpecError(path, f"numeric constant exceeds {MAX_BITS} bits",
                        "use numbers of ordinary size", line)
    return value


def apply_float(name: str, args: list[float]) -> float:
    """``name(*args)`` in floating point: ``inf`` on overflow, ``nan`` when undefined."""
    try:
        return float(_FLOAT_BY_NAME[name](*args))
    except OverflowError:
        return math.inf
    except (ValueError, ZeroDivisionError, TypeError):
        return math.nan


def approx(value: sp.Basic) -> float:
    """Floating-point estimate of a numeric SymPy tree without SymPy's evaluator.

    ``inf`` when it overflows; ``nan`` when undefined, complex or not understood.
    """
    try:
        if value.is_Rational:
            return value.p / value.q
        if value is sp.pi:
            return math.pi
        if value is sp.E:
            return math.e
        args = [approx(arg) for arg in value.args]
        if value.is_Add:
            return math.fsum(args)
        if value.is_Mul:
            return math.prod(args)
        if value.is_Pow:
            out = args[0] ** args[1]
            return out if isinstance(out, float) else math.nan
        func = _FLOAT_FUNCS.get(type(value))
        return math.nan if func is None else float(func(*args))
    except OverflowError:
        return math.inf
    except (ValueError, ZeroDivisionError, TypeError):
        return math.nan


def _bit_size(value: sp.Rational) -> int:
    return max(abs(value.p).bit_length(), value.q.bit_length())


def _plain_rationals(value: sp.Basic) -> list[sp.Rational]:
    """Rational constants reachable through Add, Mul and Pow nodes (not inside functions)."""
    out, stack = [], [value]
    while stack:
        node = stack.pop()
        if node.is_Rational:
            out.append(node)
        elif node.is_Add or node.is_Mul or node.is_Pow:
            stack.extend(node.args)
    return out


def root_degree(value: sp.Expr) -> int:
    """Upper bound on the algebraic degree of a numeric expression (1 if not numeric)."""
    if not value.is_number:
        return 1
    degree = 1
    for power in value.atoms(sp.Pow):
        if power.exp.is_Rational and not power.exp.is_Integer:
            degree *= power.exp.q
    return degree


def show(text: str) -> str:
    return repr(text if len(text) <= 60 else text[:57] + "...")
