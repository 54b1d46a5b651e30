"""The elementary functions chainsym knows: the one table every stage reads.

``SPEC_FUNCTIONS`` are the ones a spec's expressions may call (the parser's whitelist);
``DERIVED_FUNCTIONS`` may appear in derived expressions only (SymPy's simplification can
introduce them) and are translated like the others. For each: its SymPy class, the number of
arguments, the CasADi operation, the NumPy function (vectorised numeric checks) and the float
function (magnitude estimates while parsing).
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import Callable

import sympy as sp


@dataclass(frozen=True)
class MathFunction:
    name: str                    # as written in a spec
    sympy: type                  # the SymPy function class
    arity: int
    casadi_name: str             # CasADi and NumPy are imported only when asked for (a spec
    numpy_name: str              # loads without them)
    scalar: Callable[..., float]

    @property
    def casadi(self) -> Callable:
        return getattr(importlib.import_module("casadi"), self.casadi_name)

    @property
    def numpy(self) -> Callable:
        return getattr(importlib.import_module("numpy"), self.numpy_name)


def _sign(v: float) -> float:
    return float((v > 0) - (v < 0))


SPEC_FUNCTIONS: tuple[MathFunction, ...] = (
    MathFunction("sin", sp.sin, 1, "sin", "sin", math.sin),
    MathFunction("cos", sp.cos, 1, "cos", "cos", math.cos),
    MathFunction("tan", sp.tan, 1, "tan", "tan", math.tan),
    MathFunction("exp", sp.exp, 1, "exp", "exp", math.exp),
    MathFunction("log", sp.log, 1, "log", "log", math.log),
    MathFunction("sqrt", sp.sqrt, 1, "sqrt", "sqrt", math.sqrt),
    MathFunction("Abs", sp.Abs, 1, "fabs", "abs", abs),
    MathFunction("sign", sp.sign, 1, "sign", "sign", _sign),
    MathFunction("tanh", sp.tanh, 1, "tanh", "tanh", math.tanh),
    MathFunction("atan2", sp.atan2, 2, "atan2", "arctan2", math.atan2),
)

DERIVED_FUNCTIONS: tuple[MathFunction, ...] = (
    MathFunction("atan", sp.atan, 1, "atan", "arctan", math.atan),
    MathFunction("asin", sp.asin, 1, "asin", "arcsin", math.asin),
    MathFunction("acos", sp.acos, 1, "acos", "arccos", math.acos),
    MathFunction("sinh", sp.sinh, 1, "sinh", "sinh", math.sinh),
    MathFunction("cosh", sp.cosh, 1, "cosh", "cosh", math.cosh),
)

#: spec name -> (SymPy function, number of arguments): the parser's whitelist
WHITELIST: dict[str, tuple[Callable, int]] = {f.name: (f.sympy, f.arity) for f in SPEC_FUNCTIONS}
#: SymPy class -> entry, for every function a derived expression may hold (sqrt is not a
#: class: SymPy writes it as a power, x**(1/2))
BY_SYMPY: dict[type, MathFunction] = {f.sympy: f for f in SPEC_FUNCTIONS + DERIVED_FUNCTIONS
                                      if isinstance(f.sympy, type)}
#: spec name -> entry (spec and derived functions)
BY_NAME: dict[str, MathFunction] = {f.name: f for f in SPEC_FUNCTIONS + DERIVED_FUNCTIONS}
