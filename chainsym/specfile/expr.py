"""The spec expression language, parsed without eval.

Text is parsed with ``ast.parse(text, mode="eval")`` and the SymPy tree is built here node by
node from a whitelist: numeric literals (exact ``Rational``s from their literal text), ``+ - *
/ **`` (binary and unary), parentheses, the names the caller declares, ``pi`` and calls of
``sin cos tan exp log sqrt Abs sign tanh atan2``. Anything else is a ``SpecError`` naming the
construct. Raw text never reaches ``eval``, ``exec``, ``sympify``, ``parse_expr`` or
``lambdify``.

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
  is estimated at more than 2000 terms or 50,000 nodes (``symbolic.budget``), e.g.
  ``(X + Y + theta + 1)**64`` (47,905 terms) or a sum of ``sin(k*(X + theta))`` for
  k = 1..59.

Messages quote at most 60 characters of the expression.
"""

from __future__ import annotations

import ast
import difflib
import math
import warnings
from decimal import Decimal, InvalidOperation
from typing import Any, Callable, Mapping

import sympy as sp

from ..errors import SpecError
from ..model.budget import count, expansion_estimate
from ..model.functions import BY_NAME, BY_SYMPY, WHITELIST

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

#: name -> (SymPy function, number of arguments): the whitelist (model/functions.py)
FUNCTIONS: dict[str, tuple[Callable[..., sp.Expr], int]] = WHITELIST

CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}

_BINOPS: dict[type, str] = {
    ast.FloorDiv: "floor division (//)",
    ast.Mod: "modulo (%)",
    ast.MatMult: "matrix product (@)",
    ast.LShift: "shift (<<)",
    ast.RShift: "shift (>>)",
    ast.BitOr: "bitwise or (|)",
    ast.BitAnd: "bitwise and (&)",
    ast.BitXor: "bitwise xor (^)",
}

_CONSTRUCTS: dict[type, str] = {
    ast.Attribute: "attribute access",
    ast.Subscript: "subscript",
    ast.Slice: "slice",
    ast.Lambda: "lambda",
    ast.ListComp: "comprehension",
    ast.SetComp: "comprehension",
    ast.DictComp: "comprehension",
    ast.GeneratorExp: "generator expression",
    ast.Compare: "comparison",
    ast.BoolOp: "boolean operator (and/or)",
    ast.IfExp: "conditional expression",
    ast.Tuple: "tuple",
    ast.List: "list",
    ast.Dict: "dict",
    ast.Set: "set",
    ast.NamedExpr: "assignment expression (:=)",
    ast.JoinedStr: "f-string",
    ast.FormattedValue: "f-string",
    ast.Starred: "star argument",
    ast.Await: "await",
    ast.Yield: "yield",
    ast.YieldFrom: "yield",
}

_ALLOWED_HINT = ("use numbers, + - * / **, parentheses, declared names, pi and "
                 "sin cos tan exp log sqrt Abs sign tanh atan2")


def parse_expr_safe(text_or_number: Any, allowed: Mapping[str, sp.Symbol], path: str,
                    line: int | None = None) -> sp.Expr:
    """Parse a spec expression (string, int or float) into SymPy using only ``allowed`` names.

    Raises ``SpecError`` (with ``path`` and ``line``) for anything outside the language.
    """
    value = text_or_number
    if isinstance(value, bool):
        raise SpecError(path, f"expected an expression, got the boolean {value}",
                        "write a number or a quoted expression", line)
    if isinstance(value, int):
        return _check_bits(sp.Integer(value), path, line)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SpecError(path, f"expected a finite number, got {value}",
                            "write a finite number", line)
        return _check_bits(sp.Rational(repr(value)), path, line)
    if not isinstance(value, str):
        raise SpecError(path, f"expected an expression (string or number), got "
                        f"{_type_name(value)}", "write a number or a quoted expression", line)
    return _Parser(allowed, path, line).parse(value)


def _type_name(value: Any) -> str:
    if value is None:
        return "nothing (null)"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return type(value).__name__


def _check_bits(value: sp.Expr, path: str, line: int | None) -> sp.Expr:
    if isinstance(value, sp.Rational) and _bit_size(value) > MAX_BITS:
        raise SpecError(path, f"numeric constant exceeds {MAX_BITS} bits",
                        "use numbers of ordinary size", line)
    return value


class _Parser:
    """Builds one SymPy expression from the AST of one text."""

    def __init__(self, allowed: Mapping[str, sp.Symbol], path: str, line: int | None):
        self.allowed = allowed
        self.path = path
        self.line = line
        self.text = ""

    def error(self, message: str, hint: str | None = _ALLOWED_HINT) -> SpecError:
        return SpecError(self.path, message, hint, self.line)

    def parse(self, raw: str) -> sp.Expr:
        if len(raw) > MAX_TEXT:
            raise self.error(f"expression is longer than {MAX_TEXT} characters",
                             "split the model into shorter expressions")
        if "#" in raw:
            raise self.error("comments (#) are not allowed in expressions",
                             "remove the # and what follows")
        text = " ".join(raw.split())
        if not text:
            raise self.error("empty expression", "write a number or an expression")
        self.text = text
        try:
            with warnings.catch_warnings():
                # e.g. "1if x else 0" warns "invalid decimal literal" on stderr: the error
                # below (or the refused construct) is the one message the user gets
                warnings.simplefilter("ignore")
                tree = ast.parse(text, mode="eval")
        except SyntaxError as exc:
            where = f" at column {exc.offset}" if exc.offset else ""
            raise self.error(f"syntax error in expression {_show(text)}{where}: "
                             f"{exc.msg}", "check the brackets and operators") from None
        except (ValueError, RecursionError, MemoryError) as exc:
            raise self.error(f"cannot parse expression {_show(text)}: {exc}",
                             "check the brackets and operators") from None
        self._check_depth(tree)
        try:
            result = self.build(tree.body)
            self._check_real(result)
            self._check_expansion(result)
        except SpecError:
            raise
        except Exception as exc:  # SymPy evaluation failures (overflow etc.)
            raise self.error(f"expression {_show(text)} cannot be evaluated "
                             f"({type(exc).__name__})", "simplify the constants") from None
        return result

    def _check_expansion(self, result: sp.Expr) -> None:
        """Refuse an expression the derivation could not expand in reasonable time."""
        terms, nodes = expansion_estimate(result)
        if terms > MAX_EXPANDED_TERMS or nodes > MAX_EXPANDED_NODES:
            size = (f"{count(terms)} terms" if terms > MAX_EXPANDED_TERMS
                    else f"{count(nodes)} nodes")
            raise self.error(f"expression {_show(self.text)} is too large to derive with: "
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
            raise self.error(f"expression {_show(self.text)} is undefined or infinite",
                             "look for a division by zero or log(0)")
        complex_pow = any(p.base.is_Rational and p.base < 0 and not p.exp.is_integer
                          for p in result.atoms(sp.Pow))
        if result.has(sp.I) or complex_pow:
            raise self.error(f"expression {_show(self.text)} is not real",
                             "avoid roots and logarithms of negative numbers")

    def build(self, node: ast.AST) -> sp.Expr:
        if isinstance(node, ast.Constant):
            return self._constant(node)
        if isinstance(node, ast.Name):
            return self._name(node.id)
        if isinstance(node, ast.BinOp):
            left, right = self.build(node.left), self.build(node.right)
            return self._guard(self._binop(node.op, left, right))
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.USub):
                return self._guard(-self.build(node.operand))
            if isinstance(node.op, ast.UAdd):
                return self.build(node.operand)
            op = "boolean operator (not)" if isinstance(node.op, ast.Not) else "bitwise not (~)"
            raise self.error(f"{op} is not allowed")
        if isinstance(node, ast.Call):
            return self._guard(self._call(node))
        what = _CONSTRUCTS.get(type(node), type(node).__name__)
        if isinstance(node, ast.Attribute):
            what = f"attribute access (.{node.attr})"
        raise self.error(f"{what} is not allowed in expressions")

    def _guard(self, value: sp.Expr) -> sp.Expr:
        """Check an intermediate result: constant sizes, algebraic degree, magnitude."""
        for atom in value.atoms(sp.Rational):
            _check_bits(atom, self.path, self.line)
        self._check_degree(_root_degree(value))
        self._check_real(value)
        if value.is_number:
            approx = _approx(value)
            if math.isnan(approx):
                raise self.error(f"expression {_show(self.text)} has a constant part that is "
                                 "not a real number", "avoid roots and logarithms of "
                                 "negative numbers")
            self._check_magnitude(approx)
        return value

    def _constant(self, node: ast.Constant) -> sp.Expr:
        value = node.value
        if isinstance(value, bool) or value is None or value is Ellipsis:
            raise self.error(f"the constant {value!r} is not allowed")
        if isinstance(value, int):
            return _check_bits(sp.Integer(value), self.path, self.line)
        if isinstance(value, float):
            literal = (ast.get_source_segment(self.text, node) or repr(value)).replace("_", "")
            try:
                dec = Decimal(literal)
            except InvalidOperation:
                dec = Decimal(repr(value))
            if not dec.is_finite() or abs(dec.adjusted()) > MAX_DECIMAL_EXPONENT:
                raise self.error(f"numeric literal {literal[:40]} is out of range",
                                 "use numbers of ordinary size")
            num, den = dec.as_integer_ratio()
            return _check_bits(sp.Rational(num, den), self.path, self.line)
        if isinstance(value, complex):
            raise self.error("complex literals are not allowed", "use real numbers")
        if isinstance(value, (str, bytes)):
            raise self.error("string literals are not allowed inside expressions",
                             "remove the inner quotes")
        raise self.error(f"the literal {type(value).__name__} is not allowed")

    def _name(self, name: str) -> sp.Expr:
        if name.startswith("__") and name.endswith("__"):
            raise self.error(f"dunder name {name!r} is not allowed")
        if name in self.allowed:
            return self.allowed[name]
        if name in CONSTANTS:
            return CONSTANTS[name]
        if name in FUNCTIONS:
            raise self.error(f"function {name!r} must be called with arguments",
                             f"write {name}(...)")
        raise self.error(f"undeclared name {name!r}", self._suggest(name))

    def _suggest(self, name: str) -> str:
        candidates = sorted(set(self.allowed) | set(CONSTANTS))
        close = difflib.get_close_matches(name, candidates, n=1)
        if close:
            return f"did you mean {close[0]!r}?"
        shown = ", ".join(candidates[:12]) + (", ..." if len(candidates) > 12 else "")
        return f"names allowed here: {shown}" if shown else "no names are allowed here"

    def _binop(self, op: ast.operator, left: sp.Expr, right: sp.Expr) -> sp.Expr:
        if isinstance(op, ast.Add):
            return left + right
        if isinstance(op, ast.Sub):
            return left - right
        if isinstance(op, ast.Mult):
            return left * right
        if isinstance(op, ast.Div):
            return left / right
        if isinstance(op, ast.Pow):
            return self._pow(left, right)
        what = _BINOPS.get(type(op), type(op).__name__)
        hint = "use ** for powers" if isinstance(op, ast.BitXor) else _ALLOWED_HINT
        raise self.error(f"{what} is not allowed", hint)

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
                raise self.error(f"exponent {_show(str(exponent))} exceeds "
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
            self._check_degree(_root_degree(base) * exponent.q)
        return sp.Pow(base, exponent)

    def _check_degree(self, degree: int) -> None:
        if degree > MAX_ROOT_DEGREE:
            raise self.error(f"numeric constant combines roots of total order {degree} "
                             f"(more than {MAX_ROOT_DEGREE})",
                             "use fewer roots of constants, or decimal values")

    def _call(self, node: ast.Call) -> sp.Expr:
        if not isinstance(node.func, ast.Name):
            what = _CONSTRUCTS.get(type(node.func), type(node.func).__name__)
            if isinstance(node.func, ast.Attribute):
                what = f"attribute access (.{node.func.attr})"
            raise self.error(f"call of {what} is not allowed")
        name = node.func.id
        if name.startswith("__") and name.endswith("__"):
            raise self.error(f"dunder name {name!r} is not allowed")
        if name not in FUNCTIONS:
            close = difflib.get_close_matches(name, list(FUNCTIONS), n=1)
            hint = f"did you mean {close[0]!r}?" if close else _ALLOWED_HINT
            raise self.error(f"call of {name!r} is not allowed", hint)
        if node.keywords:
            raise self.error(f"keyword arguments in {name}(...) are not allowed",
                             "pass arguments by position")
        if any(isinstance(arg, ast.Starred) for arg in node.args):
            raise self.error(f"star arguments in {name}(...) are not allowed",
                             "pass arguments by position")
        func, arity = FUNCTIONS[name]
        if len(node.args) != arity:
            plural = "argument" if arity == 1 else "arguments"
            raise self.error(f"{name} takes {arity} {plural}, got {len(node.args)}",
                             f"write {name}(x)" if arity == 1 else f"write {name}(y, x)")
        args = [self.build(arg) for arg in node.args]
        degree = 1
        for arg in args:
            degree *= _root_degree(arg)
        self._check_degree(degree)
        if all(arg.is_number for arg in args):
            self._check_magnitude(_apply_float(name, [_approx(arg) for arg in args]))
        if name == "exp":
            self._check_exp_arg(args[0])
        return func(*args)

    def _check_exp_arg(self, arg: sp.Expr) -> None:
        """SymPy rewrites exp(c*log(b)) as b**c: apply the power guard to such terms."""
        for term in sp.Add.make_args(arg):
            factors = sp.Mul.make_args(term)
            logs = [f for f in factors if isinstance(f, sp.log)]
            others = [f for f in factors if not isinstance(f, sp.log)]
            if len(logs) != 1 or not all(f.is_number for f in others):
                continue
            reach = abs(_approx(sp.Mul(*others))) if others else 1.0
            bits = max((_bit_size(r) for r in _plain_rationals(logs[0].args[0])
                        if abs(r) != 1), default=0)
            if reach > MAX_POW_EXPONENT or bits * reach > MAX_BITS or math.isnan(reach):
                raise self.error(f"exp(c*log(b)) in {_show(self.text)} would build a power "
                                 f"b**c beyond the limits", "use smaller constants")

    def _check_magnitude(self, approx: float) -> None:
        if math.isinf(approx) or abs(approx) > MAX_MAGNITUDE:
            raise self.error(f"a constant in {_show(self.text)} exceeds {MAX_MAGNITUDE:g} in "
                             "magnitude", "use numbers of ordinary size")


_FLOAT_BY_NAME: dict[str, Callable[..., float]] = {n: f.scalar for n, f in BY_NAME.items()}
_FLOAT_FUNCS: dict[type, Callable[..., float]] = {c: f.scalar for c, f in BY_SYMPY.items()}


def _apply_float(name: str, args: list[float]) -> float:
    """``name(*args)`` in floating point: ``inf`` on overflow, ``nan`` when undefined."""
    try:
        return float(_FLOAT_BY_NAME[name](*args))
    except OverflowError:
        return math.inf
    except (ValueError, ZeroDivisionError, TypeError):
        return math.nan


def _approx(value: sp.Basic) -> float:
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
        args = [_approx(arg) for arg in value.args]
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


def _root_degree(value: sp.Expr) -> int:
    """Upper bound on the algebraic degree of a numeric expression (1 if not numeric)."""
    if not value.is_number:
        return 1
    degree = 1
    for power in value.atoms(sp.Pow):
        if power.exp.is_Rational and not power.exp.is_Integer:
            degree *= power.exp.q
    return degree


def _show(text: str) -> str:
    return repr(text if len(text) <= 60 else text[:57] + "...")
