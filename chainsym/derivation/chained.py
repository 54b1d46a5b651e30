"""Form A: the map of a physical robot to chained form (docs/math.md, sections 1, 6, 8).

Given q' = h(q, u, d), a chained state map x = c(q) and a chained input map v = S(q, x) u,
verify that x' = g1(x) v1 + g2 v2 + phi(q, d) holds identically, extract phi, and form the
input map S and T = S^{-1}. A spec whose maps are not of chained form is an input error that
prints the residual.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..errors import SpecError
from ..model.spec import FormA
from ..model.symbols import chained_symbols, input_symbols, sym
from . import group
from ..model.budget import OverTime, count, expansion_estimate, time_limited, tree_size
from .numeric import (REL_TOL, is_zero, max_rel_at_random,
                      simplify_matrix, simplify_quick, symbolic_zero)

#: Largest estimated expansion (nodes) of one row of the Jacobian of the chained state map,
#: and of one component of x' = J h: beyond it the derivation would spend minutes in SymPy
#: (a power tower X**X**...**X of 60 levels has a derivative of about 80,000 nodes).
MAX_DERIVED_NODES = 20_000
#: Equations of the inverse map larger than this (tree nodes) are not given to sp.solve.
MAX_SOLVE_NODES = 400
#: Seconds of one sp.solve of an equation of the inverse map (``_solve_limited``).
SOLVE_SECONDS = 10.0
#: Characters of an expression shown in an error message.
SHOWN_CHARS = 300


def brief(expr) -> str:
    """``sstr(expr)``, cut to ``SHOWN_CHARS`` characters plus a count of the rest; a huge
    expression is not printed at all."""
    size = tree_size(sp.Matrix(expr) if isinstance(expr, (list, tuple)) else expr)
    if size > 50_000:
        return f"<an expression of about {count(size)} nodes>"
    try:
        text = sp.sstr(expr)
    except RecursionError:
        return f"<an expression of about {count(size)} nodes>"
    if len(text) <= SHOWN_CHARS:
        return text
    return f"{text[:SHOWN_CHARS]}... ({len(text) - SHOWN_CHARS:,} more characters)"


def _check_size(exprs, path: str, what: str) -> None:
    """Refuse, naming ``path``, a derived expression whose expansion exceeds the budget."""
    for i, e in enumerate(exprs):
        terms, nodes = expansion_estimate(e)
        if nodes > MAX_DERIVED_NODES:
            raise SpecError(f"{path}[{i}]", f"the expression is too large to derive with: "
                            f"{what} would expand to about {count(nodes)} nodes (more than "
                            f"{MAX_DERIVED_NODES:,})", "write it with fewer nested powers "
                            "and functions; a chained state is usually a short expression "
                            "such as tan(theta) or X*cos(theta) + Y*sin(theta)")


@dataclass(frozen=True)
class ChainedTransform:
    n: int
    q: tuple[sp.Symbol, ...]
    u: tuple[sp.Symbol, ...]
    d: tuple[sp.Symbol, ...]                 # disturbance symbols
    params: tuple[sp.Symbol, ...]
    x: tuple[sp.Symbol, ...]
    v: tuple[sp.Symbol, ...]
    h: sp.ImmutableMatrix                    # q' = h(q, u, d)
    state_map: sp.ImmutableMatrix            # x = c(q)
    J: sp.ImmutableMatrix                    # dc/dq
    S: sp.ImmutableMatrix                    # v = S u, in q (x substituted by c(q))
    T: sp.ImmutableMatrix                    # u = T v, T = S^{-1}, in q
    phi: sp.ImmutableMatrix                  # uncertainty, in q and d
    inverse_map: sp.ImmutableMatrix | None   # q = c^{-1}(x), when found
    residual: float                          # max |d/dv r| / (1 + sum |terms|), 0 if symbolic
    residual_figure: str = ""                # how the chained-form check was decided
    domain: tuple = ()                       # ((symbol, lo, hi), ...) of model.domain
    #: how the transform came about: "given", "given state, derived input" or "found"
    origin: str = "given"
    #: the search's record when model.chained was left out (chained_search.FoundTransform)
    found: object = None

    def to_chained(self, expr):
        """Rewrite an expression of q in chained coordinates x, where the inverse map allows."""
        if self.inverse_map is None:
            return expr
        sub = dict(zip(self.q, self.inverse_map))
        if isinstance(expr, sp.MatrixBase):
            return simplify_matrix(expr.subs(sub))
        return simplify_quick(expr.subs(sub))


def _fixed_params(model: FormA) -> dict:
    return {sym(p): float(v) for p, v in model.parameters}


def model_domain(model) -> dict:
    """model.domain as {symbol: (lo, hi)} for the sampled checks (empty: unbounded)."""
    return {sym(name): (lo, hi) for name, lo, hi in getattr(model, "domain", ())}


def where(point: dict) -> str:
    """A sampled point, 'theta = 1.2, phi = -0.3', for messages."""
    return ", ".join(f"{k} = {float(v):.4g}" for k, v in sorted(point.items(), key=lambda kv:
                                                                  str(kv[0])))


def identity_check(expr, symbols, fixed, domain) -> tuple[float, str, dict]:
    """(ratio, figure, worst point) of the identity expr == 0: 0 when it simplifies to zero
    symbolically, else the scale-aware sampled ratio |r| / (1 + sum |terms|) in the domain."""
    if symbolic_zero(expr):
        return 0.0, "0 (symbolically)", {}
    ratio, worst, point = max_rel_at_random(expr, symbols, fixed, domain=domain)
    return ratio, (f"max |r|/(1 + sum|terms|) = {ratio:.1e} (tolerance {REL_TOL:.0e}; "
                   f"max |r| = {worst:.1e})"), point


def derived_input(model: FormA, state) -> tuple[sp.Expr, sp.Expr]:
    """v1 = x1', v2 = x2' along the kinematics with the disturbances at zero, in q and u."""
    q = [sym(s) for s in model.configuration]
    h = sp.Matrix(model.kinematics).subs({sym(dd.name): 0 for dd in model.disturbances})
    _check_size([sp.Matrix([state[i]]).jacobian(q) * h for i in (0, 1)],
                "model.chained.state", "its derivative along the kinematics")
    return tuple(simplify_quick((sp.Matrix([state[i]]).jacobian(q) * h)[0]) for i in (0, 1))


def derive_chained(model: FormA, budget: float | None = None) -> ChainedTransform:
    """The chained transform of ``model``, checked: the given one, the given state with
    the input derived (v = (x1', x2')), or one found from the kinematics
    (``chained_search``) when model.chained is left out."""
    from dataclasses import replace
    if not model.chained_given:
        from .chained_search import SEARCH_BUDGET_S, find_chained
        found = find_chained(model, SEARCH_BUDGET_S if budget is None else budget)
        # the search has already differentiated the found maps: the size budget, a guard
        # against a user's expression that would stall SymPy, is not applied to them
        ct = _derive_chained(replace(model, chained_state=found.state,
                                     chained_input=found.input), size_checked=False)
        return replace(ct, origin="found", found=found)
    if not model.chained_input:
        vin = derived_input(model, model.chained_state)
        ct = _derive_chained(replace(model, chained_input=vin))
        return replace(ct, origin="given state, derived input")
    try:
        return _derive_chained(model)
    except SpecError as exc:
        if exc.path != "model.chained.state":
            raise
        _input_difference(model)        # names the input when the state alone is fine
        raise


def _input_difference(model: FormA) -> None:
    """When the given state passes with the derived input, the given input is the fault: a
    SpecError naming the first component that differs and the difference."""
    from dataclasses import replace
    try:
        vin = derived_input(model, model.chained_state)
        _derive_chained(replace(model, chained_input=vin))
    except SpecError:
        return
    c = sp.Matrix(model.chained_state)
    x = chained_symbols(model.n)
    q = [sym(s) for s in model.configuration]
    given = [sp.sympify(e).subs(dict(zip(x, c))) for e in model.chained_input]
    for i in (0, 1):
        diff = simplify_quick(given[i] - vin[i])
        if not is_zero(diff, q + [sym(u) for u in model.velocities], _fixed_params(model),
                       domain=model_domain(model)):
            raise SpecError(f"model.chained.input[{i}]", f"v{i + 1} is not x{i + 1}' along "
                            f"the kinematics: given {brief(model.chained_input[i])}, derived "
                            f"{brief(vin[i])} (difference {brief(diff)})",
                            f"write v{i + 1} = {brief(vin[i])}, or leave model.chained.input "
                            "out to have it derived")


def _derive_chained(model: FormA, size_checked: bool = True) -> ChainedTransform:
    n = model.n
    q = tuple(sym(s) for s in model.configuration)
    u = tuple(sym(s) for s in model.velocities)
    d = tuple(sym(dd.name) for dd in model.disturbances)
    params = tuple(sym(p) for p in model.parameter_names)
    x = chained_symbols(n)
    v = input_symbols()
    fixed = _fixed_params(model)
    dom = model_domain(model)

    h = sp.Matrix(model.kinematics)
    c = sp.Matrix(model.chained_state)
    J = c.jacobian(q)
    if size_checked:
        _check_size([J[i, :] for i in range(n)], "model.chained.state", "its derivative")
        _check_size([(J[i, :] * h)[0] for i in range(n)], "model.chained.state",
                    "its derivative along the kinematics")
    S, T = _input_maps(model, c, q, u, x, size_checked)
    xdot = J * h.subs(dict(zip(u, T * sp.Matrix(v))))
    r = xdot - (group.g1(list(c)) * v[0] + group.g2(n) * v[1])
    residual, figure = _chained_form_check(r, n, q, d, v, fixed, dom)
    phi = _uncertainty(r, q, d, v, fixed, dom)
    inv = _inverse_map(c, q, x, fixed)
    S_q = simplify_matrix(S)
    T_q = simplify_matrix(T)
    return ChainedTransform(n, q, u, d, params, x, v, sp.ImmutableMatrix(h),
                            sp.ImmutableMatrix(c), sp.ImmutableMatrix(J), S_q, T_q, phi, inv,
                            residual, figure, tuple((k, lo, hi) for k, (lo, hi) in dom.items()))


def _input_maps(model: FormA, c, q, u, x, size_checked: bool):
    """(S, T): the chained input map v = S u of model.chained.input, checked linear in u
    and regular, and its inverse T = S^-1."""
    fixed, dom = _fixed_params(model), model_domain(model)
    vin = sp.Matrix(model.chained_input).subs(dict(zip(x, c)))
    S = vin.jacobian(u)
    lin = identity_check(vin - S * sp.Matrix(u), q + u, fixed, dom)[0]
    if lin > REL_TOL:
        raise SpecError("model.chained.input", f"the chained input map is not linear in the "
                        f"velocities {list(model.velocities)} (residual {lin:.3g})",
                        "write v1, v2 as linear combinations of the velocities")
    detS = simplify_quick(S.det())
    if detS == 0 or is_zero(detS, q, fixed, domain=dom):
        raise SpecError("model.chained.input", f"the chained input map S = dv/du is singular "
                        f"(det S = {brief(detS)})", "choose v1, v2 that determine the velocities")
    # a found S can be long: its 2x2 inverse from the adjugate, without the pivot search
    # (and its simplification) of S.inv()
    return S, (S.inv() if size_checked else S.adjugate() / detS)


def _chained_form_check(r, n, q, d, v, fixed, dom) -> tuple[float, str]:
    """(residual, figure) of the chained form: r = x' - g1 v1 - g2 v2 must not depend on v
    (chained form up to an additive uncertainty phi); a SpecError naming the component
    that does, or the point where x' is not finite."""
    dr = r.jacobian(v)
    residual, figure, point = identity_check(dr, q + d + v, fixed, dom)
    if residual == float("inf"):
        raise SpecError("model.chained.state", "the transform is singular inside the model's "
                        f"domain: x' is not finite at {where(point)}",
                        "give model.domain the range where the transform is valid, e.g. "
                        "theta: [-1.4, 1.4] for a map with tan(theta)")
    if residual > REL_TOL:
        shown = simplify_matrix(dr)
        bad = [i + 1 for i in range(n) if not is_zero(dr[i, :], q + d, fixed, domain=dom)]
        bad = bad or [1]
        raise SpecError("model.chained.state", f"the transform is not of chained form: "
                        f"x{bad[0]}' - (g1 v1 + g2 v2)_{bad[0]} depends on the inputs, "
                        f"d/dv of the residual = {brief(shown[bad[0] - 1, :].tolist())} "
                        f"({figure} at {where(point)})",
                        "check model.chained.state and model.chained.input against the "
                        "kinematics; x1' = v1, x2' = v2, xi' = v1 x(i-1)")
    return residual, figure


def _uncertainty(r, q, d, v, fixed, dom) -> sp.ImmutableMatrix:
    """phi = r at v = 0, which must vanish with the disturbances (else a SpecError)."""
    phi = simplify_matrix(r.subs({vv: 0 for vv in v}))
    drift = identity_check(phi.subs({dd: 0 for dd in d}), q, fixed, dom)[0]
    if drift > REL_TOL:
        raise SpecError("model.chained.state", "the transform leaves a drift not explained by "
                        f"the disturbances: phi(d = 0) = {brief(list(phi.subs({dd: 0 for dd in d})))}",
                        "the chained form must hold exactly when the disturbances vanish")
    return phi


def _solve_limited(e, var) -> list | None:
    """The roots of e = 0 for ``var`` (``sp.solve``) within ``SOLVE_SECONDS``; past them,
    without SymPy's simplification of the roots (where its ``trigsimp`` spends minutes on
    a second trailer's map), within as much again; None when that does not finish either."""
    for flags in ({}, {"simplify": False}):
        try:
            with time_limited(SOLVE_SECONDS):
                return sp.solve(e, var, **flags)
        except OverTime:
            continue
    return None


def _inverse_map(c: sp.Matrix, q, x, fixed) -> sp.ImmutableMatrix | None:
    """q = c^{-1}(x) by solving one-unknown equations, then a linear remainder. None when
    that does not determine q uniquely (the chained quantities then stay in q)."""
    if len(q) != len(x):
        return None
    eqs = [c[i] - x[i] for i in range(len(x))]
    sol: dict = {}
    try:
        progress = True
        while progress and len(sol) < len(q):
            progress = False
            for eq in eqs:
                e = eq.subs(sol)
                free = [s for s in q if s in e.free_symbols and s not in sol]
                if len(free) == 1 and tree_size(e) <= MAX_SOLVE_NODES:
                    roots = _solve_limited(e, free[0])
                    if roots is not None and len(roots) == 1:
                        sol[free[0]] = roots[0]
                        progress = True
        rest = [s for s in q if s not in sol]
        if rest:
            sub_eqs = [eq.subs(sol) for eq in eqs]
            if max(expansion_estimate(e)[1] for e in sub_eqs) > MAX_DERIVED_NODES:
                return None
            sub_eqs = [sp.expand(e) for e in sub_eqs]
            sub_eqs = [e for e in sub_eqs if e.free_symbols & set(rest)]
            A, b = sp.linear_eq_to_matrix(sub_eqs, rest)
            if any(s in A.free_symbols for s in rest) or A.rows < len(rest):
                return None
            vals = A.solve_least_squares(b) if A.rows > len(rest) else A.LUsolve(b)
            sol.update({s: val for s, val in zip(rest, vals)})
        inv = sp.Matrix([simplify_quick(sp.sympify(sol[s]).subs(sol)) for s in q])
    except (NotImplementedError, ValueError, TypeError, sp.SympifyError, ZeroDivisionError):
        return None
    # confirm c(q(x)) = x
    back = c.subs(dict(zip(q, inv))) - sp.Matrix(x)
    if max_rel_at_random(back, x, fixed, box=1.0)[0] > REL_TOL:
        return None
    return sp.ImmutableMatrix(inv)


def uncertainty_bounds(model: FormA, ct: ChainedTransform) -> sp.ImmutableMatrix:
    """gamma_raw_i >= |phi_i|: sum over disturbances of |d phi_i / d d_k| * bound_k
    (exact for phi linear in the disturbances, which chainsym requires for auto gamma)."""
    n = ct.n
    bounds = sp.zeros(n, 1)
    for k, dd in enumerate(model.disturbances):
        dk = ct.d[k]
        coef = ct.phi.diff(dk)
        for i in range(n):
            if coef[i] != 0:
                bounds[i] += sp.Abs(simplify_quick(coef[i])) * dd.bound
    nonlin = identity_check(ct.phi - ct.phi.jacobian(ct.d) * sp.Matrix(ct.d),
                            ct.q + ct.d, _fixed_params(model), model_domain(model))[0] \
        if ct.d else 0.0
    if nonlin > REL_TOL:
        raise SpecError("controller.gamma", "gamma: auto needs the uncertainty phi to be linear "
                        "in the disturbances", "give controller.gamma explicitly (n bounds)")
    return sp.ImmutableMatrix(bounds)
