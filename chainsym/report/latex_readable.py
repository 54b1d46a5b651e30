"""The derived quantities as the LaTeX report prints them: short, and still equal.

The emitted code keeps the form-A quantities in the robot's own coordinates: the
configuration q, the velocities u, the measured rates q' and, for the regressor, a chained
velocity xi and its rate. Written in chained coordinates x instead, they swell (the car-like
robot's C~[1,1] becomes 718,578 characters of sqrt(x3^2 + 1)), so the report prints them in
q, as ``Derivation.quantities(robot_coordinates=True)`` gives them, and

* collects each entry by the monomials of its rate-like symbols (q', u, xi, xi'), of which
  the dynamics are polynomials (C~ is linear in q', Y bilinear in (q', u) and xi), and
  simplifies each coefficient on its own: ``simplify_quick``, SymPy's ``trigsimp``,
  ``cancel`` / ``factor`` of the sine-cosine form and ``simplify``, each under a time limit
  (``budget.time_limited``) and skipped above a size; the shortest printed form wins, and
  only a form equal to the entry at random points (``numeric.max_rel_at_random``) counts;
* names the common subexpressions of a quantity whose entries are still long
  (``sympy.cse``): the entries use w_1, w_2, ... and the report lists "where w_1 = ...".
  Definitions too small to be worth a name are put back in place.

``Readable.expanded()`` substitutes the definitions back: what the report prints, as one
SymPy matrix, for checks against the emitted functions.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

import sympy as sp

from ..derivation.numeric import max_rel_at_random, simplify_quick, to_sincos
from ..model.budget import OverTime, expansion_estimate, time_limited, tree_size
from ..model.symbols import rate_name, sym, xi_rate_symbols

#: Wall-time limit of one simplification of one coefficient, and of a whole report: past
#: the total, only the bounded ``simplify_quick`` runs.
STEP_SECONDS = 4.0
TOTAL_SECONDS = 120.0
#: SymPy's ``simplify`` and ``trigsimp`` are tried only up to this many operations.
MAX_OPS_SIMPLIFY = 250
MAX_OPS_TRIGSIMP = 600
#: Entries are collected by monomials only when the expansion stays below this many terms.
MAX_COLLECT_TERMS = 3000
#: A quantity whose longest entry prints wider than this (characters of the visible
#: formula; a line holds about 90) gets named common subexpressions.
CSE_WIDTH = 240
#: A subexpression of fewer tree nodes is not worth a name (8*cos(theta)**4 has 6), nor
#: one printed in fewer than 10 characters or saving fewer than 40 in all its uses.
MIN_NAMED_NODES = 8
#: Relative tolerance of the equality of a simplified form and the entry it replaces.
EQUAL_TOL = 1e-9


@dataclass(frozen=True)
class Readable:
    """A quantity as printed: ``entries`` written with the names of ``definitions``
    ((w_k, expression) in order; an expression uses only earlier names)."""
    entries: sp.ImmutableMatrix | sp.Expr
    definitions: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()

    def expanded(self):
        """The entries with every name replaced by its definition."""
        out = self.entries
        for w, e in reversed(self.definitions):
            out = out.xreplace({w: e})
        return out


def readable_quantities(d, seconds: float = TOTAL_SECONDS) -> dict[str, object]:
    """The quantities of derivation ``d`` for the report: those of
    ``d.quantities(robot_coordinates=True)``, the form-A ones simplified and, where long,
    as ``Readable`` with named common subexpressions."""
    q = d.quantities(robot_coordinates=True)
    ct, dyn = d.chained, d.dynamics
    if ct is None:
        return q
    rates = list(ct.u) + list(ct.d)
    if dyn is not None:
        rates = list(dyn.dq) + rates + list(dyn.xi) + list(dyn.dxi)
    deadline = time.monotonic() + seconds
    out: dict[str, object] = {}
    angles = angle_difference(ct.state_map, ct.q)
    for name, value in q.items():
        if name in ("input_map", "T", "phi", "M_tilde", "C_tilde", "G_tilde", "B_tilde",
                    "Y") and isinstance(value, sp.MatrixBase):
            value = readable(value, rates, deadline, domain=_domain(ct), angles=angles)
        out[name] = value
    return out


def angle_difference(state, q) -> tuple[dict, dict] | None:
    """({a: psi + b}, {psi: a - b}) for the first difference a - b of two configuration
    angles that a sine or cosine of the chained state takes (a trailer's hitch angle
    theta - theta1), else None: written in (b, psi), such a robot's maps stay short."""
    qs = set(q)
    for atom in sorted(sp.Matrix(state).atoms(sp.sin, sp.cos, sp.tan),
                       key=sp.default_sort_key):
        arg = atom.args[0]
        terms = sp.Add.make_args(arg)
        if len(terms) != 2 or not arg.free_symbols <= qs:
            continue
        (ca, a), (cb, b) = (t.as_coeff_Mul() for t in terms)
        if {ca, cb} == {1, -1} and a.is_Symbol and b.is_Symbol:
            a, b = (a, b) if ca == 1 else (b, a)
            psi = sp.Dummy("psi", real=True)
            return {a: psi + b}, {psi: a - b}
    return None


def _domain(ct) -> dict:
    return {s: (lo, hi) for s, lo, hi in ct.domain}


def readable(m: sp.MatrixBase, rates, deadline: float, domain=None, angles=None):
    """``m`` with every entry simplified (``simplify_entry``) and, when an entry is still
    wider than ``CSE_WIDTH``, as ``Readable`` with named common subexpressions."""
    simple = sp.ImmutableMatrix(m.shape[0], m.shape[1],
                                [simplify_entry(e, rates, deadline, domain, angles)
                                 for e in m])
    if max((_width(e) for e in simple), default=0) <= CSE_WIDTH:
        return simple
    return with_names(simple)



def simplify_entry(e: sp.Expr, rates, deadline: float, domain=None, angles=None) -> sp.Expr:
    """``e`` collected by the monomials of ``rates`` with each coefficient simplified
    (``simplify_coefficient``); ``e`` itself when that does not print shorter."""
    e = sp.sympify(e)
    if e.is_number or not e.free_symbols:
        return e
    present = [s for s in rates if s in e.free_symbols]
    parts = _collected(e, present)
    if parts is None:
        return simplify_coefficient(e, deadline, domain, angles)
    total = sp.S(0)
    for monomial, coef in parts:
        total += monomial * simplify_coefficient(coef, deadline, domain, angles)
    return _shortest(e, [total, simplify_coefficient(e, deadline, domain, angles)], domain)


def _collected(e: sp.Expr, present) -> list[tuple[sp.Expr, sp.Expr]] | None:
    """[(monomial, coefficient)] of ``e`` as a polynomial in ``present`` (None when it is
    not one, or expanding it would be too large)."""
    if not present or expansion_estimate(e)[0] > MAX_COLLECT_TERMS:
        return None
    try:
        poly = sp.Poly(sp.expand(e), *present)
    except (sp.PolynomialError, sp.GeneratorsNeeded):
        return None
    coeffs = [c.as_expr() if hasattr(c, "as_expr") else c for c in poly.coeffs()]
    if any(s in c.free_symbols for c in coeffs for s in present):
        return None
    return [(sp.Mul(*[g ** k for g, k in zip(present, powers)]), c)
            for powers, c in zip(poly.monoms(), coeffs)]


def simplify_coefficient(c: sp.Expr, deadline: float, domain=None, angles=None) -> sp.Expr:
    """The shortest printed of ``c``'s simplified forms that equals ``c`` at random points
    in ``domain``; each form is tried within ``STEP_SECONDS`` while the report's
    ``deadline`` lasts, and only below its size limit. ``angles`` (``angle_difference``):
    also simplified in the angle difference."""
    c = sp.sympify(c)
    if c.is_number or tree_size(c) <= 3:
        return c
    forms = [simplify_quick(c)]
    if angles is not None:
        fwd, back = angles
        forms.append(simplify_quick(c.xreplace(fwd)).xreplace(back))
        if _width(forms[-1]) < _width(forms[0]):
            forms[0], forms[-1] = forms[-1], forms[0]
    ops = sp.count_ops(c)
    tries = [(lambda e: sp.factor(sp.cancel(to_sincos(e))), MAX_OPS_TRIGSIMP),
             (sp.trigsimp, MAX_OPS_TRIGSIMP), (sp.simplify, MAX_OPS_SIMPLIFY)]
    for fn, max_ops in tries:
        left = deadline - time.monotonic()
        if ops > max_ops or left <= 0:
            continue
        try:
            with time_limited(min(STEP_SECONDS, left)):
                forms.append(fn(forms[0]))
        except OverTime:
            continue
        except (sp.PolynomialError, NotImplementedError, ValueError, TypeError,
                ZeroDivisionError, RecursionError):
            continue
    return _shortest(c, forms, domain)


def _shortest(original: sp.Expr, forms, domain=None) -> sp.Expr:
    """The form of smallest printed width among ``original`` and those of ``forms`` equal
    to it (at random points in ``domain``)."""
    best, best_width = original, _width(original)
    for f in forms:
        if f is None or f == best:
            continue
        w = _width(f)
        if w < best_width and _equal(original, f, domain):
            best, best_width = f, w
    return best


def _equal(a: sp.Expr, b: sp.Expr, domain=None) -> bool:
    free = sorted(a.free_symbols | b.free_symbols, key=str)
    try:
        ratio = max_rel_at_random(sp.Matrix([a - b]), free, None, samples=8, seed=3,
                                  domain=domain)[0]
    except (TypeError, ValueError, RecursionError, MemoryError):
        return False
    return ratio <= EQUAL_TOL


# ---- names for common subexpressions -------------------------------------------------------
def with_names(m: sp.ImmutableMatrix) -> Readable:
    """``m`` with its common subexpressions named w_1, w_2, ... (``sympy.cse``), those
    too small to deserve a name put back; ``m`` itself when nothing is worth a name."""
    names = sp.numbered_symbols("_w", start=1, cls=sp.Dummy)
    defs, reduced = sp.cse(list(m), symbols=names, order="none")
    kept: list[tuple[sp.Symbol, sp.Expr]] = []
    back: dict = {}
    for w, e in defs:
        e = e.xreplace(back)
        uses = sum(r.count(w) for r in reduced) + sum(d.count(w) for _, d in defs)
        width = _width(e)
        if tree_size(e) < MIN_NAMED_NODES or uses < 2 or width < 10 or uses * width < 40:
            back[w] = e
        else:
            kept.append((w, e))
    entries = [r.xreplace(back) for r in reduced]
    # numbered in order: w_1, w_2, ... without gaps
    renamed = {w: sp.Symbol(f"w_{k}") for k, (w, _) in enumerate(kept, start=1)}
    kept = [(renamed[w], e.xreplace(renamed)) for w, e in kept]
    entries = [r.xreplace(renamed) for r in entries]
    if not kept:
        return Readable(m)
    return Readable(sp.ImmutableMatrix(m.shape[0], m.shape[1], entries), tuple(kept))


def coordinates_note(d) -> str:
    """The report's sentence on the coordinates of the form-A quantities ("" for form B)."""
    ct = d.chained
    if ct is None:
        return ""
    q = ", ".join(sp.latex(s) for s in ct.q)
    text = ("The input maps, $\\phi$ and the dynamics below are written in the robot's own "
            f"coordinates $q = ({q})$ and velocities $u$, as the generated code evaluates "
            "them (in the chained coordinates $x$ they are far longer)")
    if d.dynamics is not None:
        text += ("; $\\dot q$ is the measured configuration velocity and $\\xi$, "
                 "$\\dot\\xi$ the chained velocity and its rate of the regressor $Y$")
    return text + (". Each entry is simplified and checked equal to the derived one at random "
                   "points of the domain; $w_1, w_2, \\dots$ name common subexpressions.\n")


def symbol_names(d) -> dict:
    """LaTeX names of the report's symbols SymPy would print as text: \\varepsilon_{1} for
    eps1, \\dot{\\theta} for dtheta, \\dot{\\xi}_{1} for dxi1 (the others print as SymPy
    names them)."""
    ct, dyn = d.chained, d.dynamics
    out: dict = {}
    for e in d.transverse.eps:                      # eps1 -> \varepsilon_{1}
        k = e.name[3:]
        out[e] = r"\varepsilon" + ("_{" + k + "}" if k else "")
    if ct is None:
        return out
    for s in ct.q:
        out[sym(rate_name(s.name))] = r"\dot{" + sp.latex(s) + "}"
    if dyn is not None:
        for k, dxi in enumerate(xi_rate_symbols(), start=1):
            out[dxi] = r"\dot{\xi}_{" + str(k) + "}"
    return out


def _width(e) -> int:
    return visible_width(latex_math(e))


# ---- printing: one formula, its width, and its lines ------------------------------------------
def latex_math(expr, names: dict | None = None) -> str:
    """``expr`` as math-mode LaTeX on one line: matrices as arrays in parentheses, rate
    symbols by ``names`` (``symbol_names``)."""
    return " ".join(sp.latex(expr, mat_delim="(", mat_str="array", long_frac_ratio=2,
                             symbol_names=names or {}).split())


def _group(tex: str, at: int) -> int:
    """The index just past the brace group that opens at ``tex[at] == '{'``."""
    depth = 0
    for k in range(at, len(tex)):
        if tex[k] == "{":
            depth += 1
        elif tex[k] == "}":
            depth -= 1
            if depth == 0:
                return k + 1
    return len(tex)


#: Printed widths of commands (in characters) other than one: operator names and spaces
_COMMAND_WIDTH = {**{f: 3 for f in ("sin", "cos", "tan", "cot", "sec", "csc", "exp", "log",
                                    "sinh", "cosh", "tanh", "atan", "asin", "acos")},
                  **{c: 0 for c in ("left", "right", "Bigl", "Bigr", "displaystyle", ",")},
                  "sqrt": 1, "quad": 2, "qquad": 4}


def visible_width(tex: str) -> int:
    """A crude width of math ``tex`` in characters: an operator name counts three, other
    commands one, braces and scripts none, and a fraction as its wider part (numerator or
    denominator)."""
    out, k = 0, 0
    while k < len(tex):
        if tex.startswith("\\frac{", k):
            a_end = _group(tex, k + 5)
            b_end = _group(tex, a_end) if a_end < len(tex) and tex[a_end] == "{" else a_end
            out += max(visible_width(tex[k + 6:a_end - 1]),
                       visible_width(tex[a_end + 1:b_end - 1])) + 1
            k = b_end
            continue
        mo = re.match(r"\\(left|right|begin\{array\}\{[a-z]*\}|end\{array\})", tex[k:])
        if mo:
            k += mo.end()
            continue
        mo = re.match(r"\\([a-zA-Z]+)", tex[k:])
        if mo:
            out, k = out + _COMMAND_WIDTH.get(mo.group(1), 1), k + mo.end()
            continue
        out += 0 if tex[k] in "{}^_ \t\n" else 1
        k += 1
    return out


def _signed(tex: str, first: bool) -> str:
    if first:
        return tex
    return "- " + tex[1:].lstrip() if tex.startswith("-") else "+ " + tex


def _split_product(expr, width: int, names) -> list[str] | None:
    """Lines of a product c f1 f2 ... / d whose long factors are sums (or powers of sums):
    the short factors first, then each long factor in parentheses over its own lines
    (None when no factor is such a sum, or the denominator is long: ``_split_quotient``)."""
    num, den = sp.fraction(sp.factor_terms(expr) if expr.is_Mul else expr)
    factors = sp.Mul.make_args(num)
    wide = [f for f in factors if (f.is_Add or (f.is_Pow and f.base.is_Add))
            and visible_width(latex_math(f, names)) > width // 2]
    if not wide:
        return None
    rest = sp.Mul(*[f for f in factors if all(f is not w for w in wide)]) / den
    head = "" if rest == 1 else ("-" if rest == -1 else latex_math(rest, names) + " ")
    if rest.is_Add:
        head = r"\left(" + latex_math(rest, names) + r"\right) "
    if visible_width(head) > width // 2:
        return None                       # a long denominator: _split_quotient's case
    lines = [head]
    for f in wide:
        base, power = (f.base, f.exp) if f.is_Pow else (f, 1)
        inner = _wrapped(split_lines(base, width - 8, names))
        if power != 1:
            inner[-1] += "^{" + sp.latex(power) + "}"
        lines[-1] += inner[0]
        lines += inner[1:]
    return lines if len(lines) > 1 else None


def _wrapped(lines: list[str]) -> list[str]:
    return ([r"\Bigl(" + lines[0]] + lines[1:-1] + [lines[-1] + r"\Bigr)"]
            if len(lines) > 1 else [r"\left(" + lines[0] + r"\right)"])


def _split_quotient(expr, width: int, names) -> list[str] | None:
    """Lines of a quotient N / D whose denominator is long: (N) over its lines, then
    / (D) over its lines (None when it has no denominator)."""
    num, den = sp.fraction(expr)
    if den == 1:
        return None
    top = _wrapped(split_lines(num, width - 6, names)) if num.is_Add else \
        split_lines(num, width - 6, names)
    bottom = _wrapped(split_lines(den, width - 8, names)) if not den.is_Atom \
        else [latex_math(den, names)]
    return top + [r"\Big/ " + bottom[0]] + bottom[1:]


def split_lines(expr, width: int, names: dict | None = None) -> list[str]:
    """``expr`` as lines of math of at most about ``width`` characters each: a sum broken
    between its terms, a long term of a product with a sum in it broken inside that sum;
    each line after the first starts with its sign. What cannot be broken stays one line."""
    tex = latex_math(expr, names)
    if visible_width(tex) <= width or not isinstance(expr, sp.Expr):
        return [tex]
    if not expr.is_Add:
        return (_split_product(expr, width, names) or _split_quotient(expr, width, names)
                or [tex])
    lines: list[str] = []
    line, used = "", 0
    for k, term in enumerate(expr.as_ordered_terms()):
        t = latex_math(term, names)
        tw = visible_width(t)
        if tw > width:
            parts = split_lines(term, width, names)
            if len(parts) > 1:
                if line:
                    lines.append(line)
                parts[0] = _signed(parts[0], k == 0)
                lines += parts[:-1]
                line, used = parts[-1], visible_width(parts[-1])
                continue
        t = _signed(t, k == 0)
        if line and used + tw > width:
            lines.append(line)
            line, used = t, tw
        else:
            line, used = (line + " " + t if line else t), used + tw + 1
    if line:
        lines.append(line)
    return lines
