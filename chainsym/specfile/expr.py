"""The spec expression language, parsed without eval.

Text is parsed with ``ast.parse(text, mode="eval")`` and the SymPy tree is built here node by
node from a whitelist: numeric literals (exact ``Rational``s from their literal text), ``+ - *
/ **`` (binary and unary), parentheses, the names the caller declares, ``pi`` and calls of
``sin cos tan exp log sqrt Abs sign tanh atan2``. Anything else is a ``SpecError`` naming the
construct. Raw text never reaches ``eval``, ``exec``, ``sympify``, ``parse_expr`` or
``lambdify``.

The blow-up guards (sizes, depth, constants, powers, expansion) are in ``expr_guards``.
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
from ..model.functions import WHITELIST
from .expr_guards import (MAX_DECIMAL_EXPONENT, MAX_TEXT, Guards, apply_float, approx,
                          check_bits, root_degree, show)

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
        return check_bits(sp.Integer(value), path, line)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise SpecError(path, f"expected a finite number, got {value}",
                            "write a finite number", line)
        return check_bits(sp.Rational(repr(value)), path, line)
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


class _Parser(Guards):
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
            raise self.error(f"syntax error in expression {show(text)}{where}: "
                             f"{exc.msg}", "check the brackets and operators") from None
        except (ValueError, RecursionError, MemoryError) as exc:
            raise self.error(f"cannot parse expression {show(text)}: {exc}",
                             "check the brackets and operators") from None
        self._check_depth(tree)
        try:
            result = self.build(tree.body)
            self._check_real(result)
            self._check_expansion(result)
        except SpecError:
            raise
        except Exception as exc:  # SymPy evaluation failures (overflow etc.)
            raise self.error(f"expression {show(text)} cannot be evaluated "
                             f"({type(exc).__name__})", "simplify the constants") from None
        return result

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

    def _constant(self, node: ast.Constant) -> sp.Expr:
        value = node.value
        if isinstance(value, bool) or value is None or value is Ellipsis:
            raise self.error(f"the constant {value!r} is not allowed")
        if isinstance(value, int):
            return check_bits(sp.Integer(value), self.path, self.line)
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
            return check_bits(sp.Rational(num, den), self.path, self.line)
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
            degree *= root_degree(arg)
        self._check_degree(degree)
        if all(arg.is_number for arg in args):
            self._check_magnitude(apply_float(name, [approx(arg) for arg in args]))
        if name == "exp":
            self._check_exp_arg(args[0])
        return func(*args)
