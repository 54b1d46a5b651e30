"""The primitive readers every part of the spec schema is built from.

``Reader`` holds the YAML line map; its methods check one value (a mapping with known keys, a
number, an integer, a string, a choice, a list, an expression) and raise a one-line
``SpecError`` with the YAML path, its line, a message and a fix.
"""

from __future__ import annotations

import difflib
import math
from typing import Any, Iterable, Mapping, Sequence

import sympy as sp

from ..errors import SpecError
from .expr import parse_expr_safe
from .yamlsafe import Located, child_path, index_path

Symbols = dict[str, sp.Symbol]


def did_you_mean(word: Any, choices: Iterable[str], what: str = "allowed") -> str:
    """A hint naming the closest of ``choices`` (or listing them)."""
    options = list(choices)
    close = difflib.get_close_matches(str(word), options, n=1)
    if close:
        return f"did you mean {close[0]!r}?"
    shown = ", ".join(options[:12]) + (", ..." if len(options) > 12 else "")
    return f"{what}: {shown}" if shown else "nothing is allowed here"


def describe(value: Any) -> str:
    """What ``value`` is, as an error message says it (never the whole value)."""
    if value is None:
        return "nothing (null)"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, str):
        return f"the string {value[:40]!r}"
    if isinstance(value, (int, float)):
        return f"the number {value!r}"
    return type(value).__name__


class Reader:
    """Holds the line map and the partial results while one spec is validated."""

    def __init__(self, located: Located):
        self.loc = located

    # ----------------------------------------------------------------------- primitives

    def error(self, path: str, message: str, hint: str | None = None) -> SpecError:
        return SpecError(path, message, hint, self.loc.line(path))

    def mapping(self, value: Any, path: str, required: Sequence[str] = (),
                optional: Sequence[str] = (), hints: Mapping[str, str] | None = None,
                what: str = "a mapping") -> dict[str, Any]:
        """Check ``value`` is a mapping with string keys, no unknown and no missing keys."""
        if not isinstance(value, dict):
            raise self.error(path, f"expected {what}, got {describe(value)}",
                             "write key: value entries here")
        allowed = list(required) + [k for k in optional if k not in required]
        for key in value:
            if not isinstance(key, str):
                raise self.error(child_path(path, key), f"key {key!r} is not a string",
                                 "quote the key")
            if key not in allowed:
                hint = (hints or {}).get(key) or did_you_mean(key, allowed, "allowed keys")
                raise self.error(child_path(path, key), f"unknown key {key!r}", hint)
        for key in required:
            if value.get(key) is None:
                raise self.error(child_path(path, key), f"missing required key {key!r}",
                                 f"add {key}: ... under {path or 'the top level'}")
        return value

    def names_mapping(self, value: Any, path: str, what: str) -> dict[str, Any]:
        """A mapping whose keys are names (string keys, any values)."""
        if not isinstance(value, dict):
            raise self.error(path, f"expected a mapping of {what}, got {describe(value)}",
                             "write name: value entries here")
        for key in value:
            if not isinstance(key, str):
                raise self.error(child_path(path, key), f"key {key!r} is not a string",
                                 "quote the name")
        return value

    def number(self, value: Any, path: str, *, positive: bool = False,
               nonneg: bool = False) -> float:
        """A finite real number (bool refused); optionally > 0 or >= 0."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(path, f"expected a number, got {describe(value)}",
                             "write a plain number such as 0.5 (not quoted)")
        try:
            out = float(value)
        except OverflowError:
            raise self.error(path, "number is too large", "use a finite number") from None
        if not math.isfinite(out):
            raise self.error(path, f"expected a finite number, got {out}",
                             "NaN and infinity are not allowed; write a finite number")
        if positive and out <= 0:
            raise self.error(path, f"must be positive, got {out!r}", "use a number > 0")
        if nonneg and out < 0:
            raise self.error(path, f"must be non-negative, got {out!r}", "use a number >= 0")
        return out

    def integer(self, value: Any, path: str, minimum: int | None = None,
                maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(path, f"expected an integer, got {describe(value)}",
                             "write a whole number such as 3")
        if minimum is not None and value < minimum:
            raise self.error(path, f"must be at least {minimum}, got {value}",
                             f"use an integer >= {minimum}")
        if maximum is not None and value > maximum:
            raise self.error(path, f"must be at most {maximum}, got {value}",
                             f"use an integer <= {maximum}")
        return value

    def string(self, value: Any, path: str) -> str:
        if not isinstance(value, str):
            raise self.error(path, f"expected a string, got {describe(value)}",
                             "write text here (quote it if needed)")
        return value

    def boolean(self, value: Any, path: str) -> bool:
        if not isinstance(value, bool):
            raise self.error(path, f"expected true or false, got {describe(value)}",
                             "write true or false")
        return value

    def choice(self, value: Any, path: str, options: Sequence[str]) -> str:
        text = self.string(value, path)
        if text not in options:
            raise self.error(path, f"{text!r} is not one of {', '.join(options)}",
                             did_you_mean(text, options, "choose one of"))
        return text

    def seq(self, value: Any, path: str, length: int | None = None,
            min_len: int | None = None, max_len: int | None = None,
            what: str = "items") -> list[Any]:
        """A list, optionally of an exact length or a length range."""
        shape = f"a list of {length} {what}" if length is not None else f"a list of {what}"
        if not isinstance(value, list):
            raise self.error(path, f"expected {shape}, got {describe(value)}",
                             "write [a, b, ...]")
        if length is not None and len(value) != length:
            raise self.error(path, f"expected {shape}, got {len(value)}",
                             f"give exactly {length} {what}")
        if min_len is not None and len(value) < min_len:
            raise self.error(path, f"expected at least {min_len} {what}, got {len(value)}",
                             f"give at least {min_len} {what}")
        if max_len is not None and len(value) > max_len:
            raise self.error(path, f"expected at most {max_len} {what}, got {len(value)}",
                             f"give at most {max_len} {what}")
        return value

    def numbers(self, value: Any, path: str, length: int, *, positive: bool = False,
                nonneg: bool = False, what: str = "numbers") -> tuple[float, ...]:
        items = self.seq(value, path, length=length, what=what)
        return tuple(self.number(v, index_path(path, i), positive=positive, nonneg=nonneg)
                     for i, v in enumerate(items))

    def expr(self, value: Any, path: str, allowed: Mapping[str, sp.Symbol]) -> sp.Expr:
        return parse_expr_safe(value, allowed, path, self.loc.line(path))

    def bound_expr(self, value: Any, path: str, allowed: Mapping[str, sp.Symbol]) -> sp.Expr:
        """An expression that must be non-negative when it is a plain number."""
        out = self.expr(value, path, allowed)
        if out.is_number:
            try:
                numeric = float(sp.N(out))
            except (TypeError, ValueError, OverflowError):
                raise self.error(path, "bound is not a real number",
                                 "use a non-negative number") from None
            if not math.isfinite(numeric) or numeric < 0:
                raise self.error(path, f"bound must be a non-negative number, got {out}",
                                 "use a number >= 0")
        return out

    def eps(self, value: Any, path: str, n: int) -> tuple[float, ...]:
        """eps: one positive number for n = 3, a list of n - 2 for n > 3 (increasing)."""
        k = n - 2
        if n == 3 and not isinstance(value, list):
            return (self.number(value, path, positive=True),)
        if not isinstance(value, list) or len(value) != k:
            example = ", ".join(f"{0.1 * (i + 1):.1f}" for i in range(k))
            raise self.error(path, f"eps must be a list of {k} positive numbers for n = {n}, "
                             f"got {describe(value)}", f"write eps: [{example}]")
        out = tuple(self.number(v, index_path(path, i), positive=True)
                    for i, v in enumerate(value))
        for i in range(1, k):
            if out[i] <= out[i - 1]:
                raise self.error(index_path(path, i), "eps must be strictly increasing "
                                 f"(eps_{i + 1} = {out[i]} <= eps_{i} = {out[i - 1]})",
                                 "order eps_1 < eps_2 < ...")
        return out
