"""Every SymPy symbol chainsym creates itself, declared once.

A spec declares its own names (parameters, configuration, velocities, inputs, disturbances);
``sym(name)`` turns each into a real symbol. The derivation adds symbols of its own: time,
the chained state, the group product's second argument, the transverse coordinates, the
chained inputs, the transverse angles and radii and their rates, the chained velocities of
the dynamics, and the measured rate ``d<q>`` of every configuration variable ``q``. SymPy
identifies symbols by name, so a spec name equal to one of these would silently become that
symbol. ``FAMILIES`` lists them with the function that makes them and the names they take;
the loader's reserved-name rule (``reserved_by``) is derived from this table, so declaring a
family here reserves its names.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Iterable

import sympy as sp


def sym(name: str) -> sp.Symbol:
    """The one way chainsym makes a symbol: real-valued, named as in the spec."""
    return sp.Symbol(name, real=True)


#: Symbol for time in every expression.
T_SYM = sym("t")


def chained_symbols(n: int, prefix: str = "x") -> tuple[sp.Symbol, ...]:
    """``prefix``1 .. ``prefix``n: the chained state (x), the group product's second
    argument (y) or the transverse coordinates (z)."""
    return tuple(sym(f"{prefix}{i}") for i in range(1, n + 1))


def chained_rate_symbols(n: int) -> tuple[sp.Symbol, ...]:
    """dx1..dxn: the chained velocities x' (dynamics shown in chained coordinates)."""
    return chained_symbols(n, "dx")


def input_symbols() -> tuple[sp.Symbol, sp.Symbol]:
    """v1, v2: the chained-form inputs."""
    return sym("v1"), sym("v2")


def beta_symbols(n: int) -> tuple[sp.Symbol, ...]:
    """beta1..beta(n-2): the angles of the transverse functions."""
    return tuple(sym(f"beta{k}") for k in range(1, n - 1))


def beta_rate_symbols(n: int) -> tuple[sp.Symbol, ...]:
    """dbeta1..dbeta(n-2): beta'."""
    return tuple(sym(f"dbeta{k}") for k in range(1, n - 1))


def eps_symbols(n: int) -> tuple[sp.Symbol, ...]:
    """eps (n = 3) or eps1..eps(n-2): the radii of the transverse functions."""
    if n == 3:
        return (sym("eps"),)
    return tuple(sym(f"eps{k}") for k in range(1, n - 1))


def xi_symbols() -> tuple[sp.Symbol, sp.Symbol]:
    """xi1, xi2: a chained velocity in the dynamics' regressor."""
    return sym("xi1"), sym("xi2")


def xi_rate_symbols() -> tuple[sp.Symbol, sp.Symbol]:
    """dxi1, dxi2: xi'."""
    return sym("dxi1"), sym("dxi2")


def rate_name(q: str) -> str:
    """The name of the measured rate q' of configuration variable ``q``."""
    return f"d{q}"


def rate_symbols(configuration: Iterable[str]) -> tuple[sp.Symbol, ...]:
    """d<q> for every configuration variable q: the measured configuration velocity q'."""
    return tuple(sym(rate_name(q)) for q in configuration)


@dataclass(frozen=True)
class Family:
    """Symbols chainsym makes from one rule, and the spec names that rule takes."""

    shown: str                      # as the error messages and docs/spec.md write it
    meaning: str
    pattern: str                    # names taken, matched in full
    make: Callable[[int], tuple[sp.Symbol, ...]]   # the symbols for a chained dimension n

    def takes(self, name: str) -> bool:
        return re.fullmatch(self.pattern, name, re.DOTALL) is not None


#: The fixed families. Some patterns take more than the symbols made (x0, beta_a): such names
#: would read as one of chainsym's own in the derivation's output.
FAMILIES: tuple[Family, ...] = (
    Family("t", "time", r"t", lambda n: (T_SYM,)),
    Family("x1..xn", "the chained state", r"x[0-9]+", chained_symbols),
    Family("y1..yn", "the second argument of the group product", r"y[0-9]+",
           lambda n: chained_symbols(n, "y")),
    Family("z1..zn", "the transverse coordinates", r"z[0-9]+",
           lambda n: chained_symbols(n, "z")),
    Family("dxi1, dxi2", "the rates xi'", r"dxi[12]", lambda n: xi_rate_symbols()),
    Family("dx1..dxn (any name starting with dx)", "the chained velocities x'", r"dx.*",
           chained_rate_symbols),
    Family("v1, v2", "the chained inputs", r"v[12]", lambda n: input_symbols()),
    Family("beta1.. (any name starting with beta)", "the transverse angles", r"beta.*",
           beta_symbols),
    Family("dbeta1.. (any name starting with dbeta)", "the transverse angles' rates beta'",
           r"dbeta.*", beta_rate_symbols),
    Family("eps, eps1.. (any name starting with eps)", "the transverse radii", r"eps.*",
           eps_symbols),
    Family("xi1, xi2", "the chained velocities of the dynamics", r"xi[12]",
           lambda n: xi_symbols()),
)


def reserved_by(name: str, configuration: Iterable[str] = ()) -> str | None:
    """What chainsym uses ``name`` for, when it is one of its own symbols (a fixed family,
    or d<q> for one of the spec's configuration names); else None."""
    for q in configuration:
        if name == rate_name(q):
            return f"{q}', the rate of configuration {q} (d<q>)"
    for family in FAMILIES:
        if family.takes(name):
            return f"{family.meaning} ({family.shown})"
    return None


def reserved_summary() -> str:
    """The reserved families in one phrase, for hints."""
    return ", ".join(f.shown.split(" (")[0] for f in FAMILIES) + " and d<q> for every " \
        "configuration name q"
