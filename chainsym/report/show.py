"""``chainsym show``: print derived quantities as text, LaTeX or JSON.

JSON maps each name to SymPy's str form (``sympy.sstr``), which ``sympy.sympify`` parses
back; pass the symbols as ``locals`` (``{name: Symbol(name)}``) where a spec uses a name
SymPy gives a meaning (``I``, ``E``, ``beta``, ...). ``srepr=True`` (``--srepr``) gives
SymPy's srepr instead, which parses without locals.

``render`` takes the mapping of ``Derivation.quantities()`` and never re-derives anything, so
what is shown is exactly what the emitted code was built from.
"""

from __future__ import annotations

import difflib
import json
from typing import Iterable, Mapping

import sympy as sp

from ..derivation.quantities import DYNAMIC_QUANTITIES, FORM_A_QUANTITIES
from ..derivation.quantities import QUANTITIES as _QUANTITIES
from ..errors import SpecError

# Every name ``chainsym show`` knows, in the pipeline's order, with a one-line meaning, and
# the left-hand sides of the LaTeX output (math mode): from the one list of quantities
QUANTITIES: dict[str, str] = {name: q.meaning for name, q in _QUANTITIES.items()}
LATEX_SYMBOLS: dict[str, str] = {name: q.latex for name, q in _QUANTITIES.items()}
FORMATS = ("text", "latex", "json")

# Above this many operations (or this width) the text format uses sstr, not pretty.
_PRETTY_MAX_OPS = 400
_PRETTY_MAX_WIDTH = 160


def as_sympy(obj: object) -> sp.Basic | sp.MatrixBase:
    """A SymPy object for ``obj``; lists and tuples become matrices. Strings are refused."""
    if isinstance(obj, (sp.Basic, sp.MatrixBase)):
        return obj
    if isinstance(obj, (list, tuple)):
        return sp.ImmutableMatrix(obj)
    # strict: never parse raw text (docs/spec.md: expressions are never sympified)
    return sp.sympify(obj, strict=True)


def _absent_reason(name: str, quantities: Mapping[str, object]) -> str:
    form_b = "chained_state" not in quantities and "T" not in quantities
    if name in FORM_A_QUANTITIES:
        return ("this spec is already in chained form (form B): there is no physical "
                "configuration, so no chained transform or input map")
    if name in DYNAMIC_QUANTITIES:
        if form_b:
            return ("this spec is in chained form (form B), which has no dynamics; "
                    "dynamic quantities exist only for form A models")
        return "this spec's model has no dynamics section"
    if name == "G_inv":
        return ("G^-1 has a closed form only for n = 3; for n > 3 the emitted code solves "
                "G w = r numerically at run time; show G instead")
    return "it is not derived for this spec"


def select(quantities: Mapping[str, object], names: Iterable[str] | None) -> list[str]:
    """The names to show, in order, after checking each; None or empty means all present."""
    if not names:
        known = [n for n in QUANTITIES if n in quantities]
        return known + [n for n in quantities if n not in QUANTITIES]
    out: list[str] = []
    for name in names:
        if name not in QUANTITIES and name not in quantities:
            by_case = [k for k in QUANTITIES if k.lower() == name.lower()]
            close = by_case or difflib.get_close_matches(name, list(QUANTITIES), n=3, cutoff=0.5)
            if close:
                hint = "did you mean " + " or ".join(f"'{c}'" for c in close) + "?"
            else:
                hint = "known quantities: " + ", ".join(QUANTITIES)
            raise SpecError("show.quantity", f"unknown quantity '{name}'", hint=hint)
        if name not in quantities:
            raise SpecError("show.quantity", f"quantity '{name}' is not available for this spec",
                            hint=_absent_reason(name, quantities))
        if name not in out:
            out.append(name)
    return out


def _text_block(name: str, expr) -> str:
    head = f"{name}: {QUANTITIES[name]}" if name in QUANTITIES else f"{name}:"
    body = None
    if sp.count_ops(expr) <= _PRETTY_MAX_OPS:
        pretty = sp.pretty(expr, wrap_line=False)
        if max(len(line) for line in pretty.splitlines() or [""]) <= _PRETTY_MAX_WIDTH:
            body = pretty
    if body is None:
        body = sp.sstr(expr)
    return head + "\n" + "\n".join("  " + line for line in body.splitlines())


def str_form(expr) -> str:
    """SymPy's str form on one line (a matrix as ``Matrix([[...], ...])``)."""
    if isinstance(expr, sp.MatrixBase):
        return f"Matrix({sp.sstr(expr.tolist())})"
    return sp.sstr(expr)


def render(quantities: dict[str, object], names: list[str] | None, fmt: str,
           srepr: bool = False) -> str:
    """Render the named quantities (all when ``names`` is None) as text, latex or json
    (str form; ``srepr`` for SymPy's srepr)."""
    if fmt not in FORMATS:
        close = difflib.get_close_matches(str(fmt), FORMATS, n=1)
        hint = f"did you mean '{close[0]}'?" if close else "use one of: " + ", ".join(FORMATS)
        raise SpecError("show.format", f"unknown format '{fmt}'", hint=hint)
    chosen = select(quantities, names)
    exprs = {name: as_sympy(quantities[name]) for name in chosen}
    if fmt == "json":
        form = sp.srepr if srepr else str_form
        return json.dumps({name: form(e) for name, e in exprs.items()}, indent=2) + "\n"
    if fmt == "latex":
        lines = []
        for name, e in exprs.items():
            body = " ".join(sp.latex(e, mat_delim="(", mat_str="array").split())
            lines.append(f"{name} = \\[ {body} \\]")
        return "\n".join(lines) + "\n"
    return "\n\n".join(_text_block(name, e) for name, e in exprs.items()) + "\n"
