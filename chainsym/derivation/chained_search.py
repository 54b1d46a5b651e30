"""Finding a chained transform from the kinematics alone (docs/math.md, "Finding the chained
form"; Murray and Sastry, "Nonholonomic motion planning: steering using sinusoids").

For q' = g1(q) u1 + g2(q) u2 with a generator gamma1 and the other field gamma2 (an input or
a constant recombination of the two), the construction needs

* D0 = span{gamma1, gamma2, ad gamma2, ..., ad^(n-2) gamma2} of rank n (ad = ad_gamma1);
* h1 with dh1.gamma2 = 0 and L_gamma1 h1 != 0: then with g^1 = gamma1 / L_gamma1 h1 the
  distribution D1 = span{gamma2, ad_g^1 gamma2, ..., ad_g^1^(n-2) gamma2} is ker dh1;
* h2 independent of h1 with dh2.D2 = 0, D2 = span{gamma2, ..., ad_g^1^(n-3) gamma2}, which is
  V ∩ ker dh1 for V = span{gamma1, gamma2, ad gamma2, ..., ad^(n-3) gamma2} (with the raw
  gamma1: V does not depend on the scaling of the generator, so D2 is found pointwise);
* x1 = h1, xn = h2, x(k-1) = L_g^1 x(k), v1 = x1', v2 = x2' along the kinematics.

h1 and h2 are searched in an ansatz: products of one parameter (or 1), one non-angular
coordinate (or 1) and one of 1, sin, cos of an angle or of a difference of two angles (plus
the bare angles). The conditions, evaluated at random points, are a linear system for the
coefficients; its null space, in reduced row echelon form over the ansatz ordered from
simple to complex, gives the candidates, with rational coefficients. For n >= 5 h1 must
also be a first integral of the Cauchy characteristic of V (computed pointwise from the
annihilator of V and its exterior derivative), which keeps the candidates few; a candidate
h1 is one null-space function or a position-like one plus or minus another. Every result is
verified numerically here, and then by the chained-form check of ``chained.derive_chained``
(the same check a given transform passes).

The search has a budget in seconds; it ends with the first candidate regular over the
domain, else with the most regular one, else with a one-line ``SpecError`` naming the
condition that failed.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
import sympy as sp

from ..errors import SpecError
from ..model.spec import FormA
from ..model.symbols import sym
from .numeric import simplify_quick

#: Seconds the search may take (the derivation's other steps are not counted).
SEARCH_BUDGET_S = 20.0
#: Random points of the linear systems and of the regularity score.
N_POINTS = 48
N_SCORE = 256
#: Relative singular-value threshold of the numerical null spaces.
NULL_TOL = 1e-7
#: Largest denominator of a recognised coefficient.
MAX_DEN = 12
#: Limit of the h1 and h2 candidates tried per generator.
MAX_H1 = 60
MAX_H2 = 6
#: The search ends after this many verified transforms when none is regular over the whole
#: domain (the most regular one is taken), so that its result does not depend on the budget.
MAX_FOUND = 4


class SearchTimeout(Exception):
    """The search's budget ran out."""


@dataclass(frozen=True)
class FoundTransform:
    """What the search found, with the figures of its conditions."""
    state: tuple[sp.Expr, ...]
    input: tuple[sp.Expr, ...]
    generator: str                   # "u1", "u2", "u1 + u2", "u1 - u2"
    h1: sp.Expr
    h2: sp.Expr
    growth: tuple[int, ...]          # ranks of span{gamma1, gamma2, ..., ad^k gamma2}
    d1_figure: str
    d2_figure: str
    regular_figure: str
    singular: str                    # "" or where L_g1 h1, det dx/dq or det S vanish
    proposed_domain: tuple[tuple[str, float, float], ...] = ()
    seconds: float = 0.0
    tried: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)


# ---- vector fields ------------------------------------------------------------------------
def bracket(f: sp.Matrix, g: sp.Matrix, q) -> sp.Matrix:
    """[f, g] = (dg/dq) f - (df/dq) g."""
    return g.jacobian(q) * f - f.jacobian(q) * g


def input_fields(model: FormA):
    """(g1, g2) of q' = g1 u1 + g2 u2 with the disturbances at zero; a drift or a q' not
    linear in the velocities is a SpecError."""
    q = [sym(s) for s in model.configuration]
    u = [sym(s) for s in model.velocities]
    d0 = {sym(dd.name): 0 for dd in model.disturbances}
    h = sp.Matrix(model.kinematics).subs(d0)
    g = [h.diff(uu) for uu in u]
    rest = (h - g[0] * u[0] - g[1] * u[1]).applyfunc(sp.expand)
    if any(e != 0 for e in rest) or any(gk.has(*u) for gk in g) or h.has(sym("t")):
        raise SpecError("model.kinematics", "chainsym can find a chained transform only for "
                        "q' = g1(q) u1 + g2(q) u2 (no drift, linear in the velocities, no t "
                        "once the disturbances are 0)", "give model.chained.state (and input)")
    return q, u, g[0], g[1]


class _Fields:
    """Lambdified vector fields over (q, parameters), evaluated at many points at once."""

    def __init__(self, q, params, fields):
        self.n, self.k = len(q), len(fields)
        entries = [f[i] for f in fields for i in range(self.n)]
        self.fn = sp.lambdify(list(q) + list(params), entries, "numpy")

    def __call__(self, Q, Pm):
        """(points, n, k) array."""
        P = Q.shape[0]
        with np.errstate(all="ignore"):
            vals = self.fn(*Q.T, *Pm.T)
        arr = np.stack([np.broadcast_to(np.asarray(v, dtype=float), (P,)) for v in vals], 1)
        return np.swapaxes(arr.reshape(P, self.k, self.n), 1, 2)


# ---- the ansatz ---------------------------------------------------------------------------
@dataclass(frozen=True)
class _Term:
    par: int | None         # parameter index
    pos: int | None         # non-angular coordinate index
    trig: tuple             # () | ("a", i) | ("sin"|"cos", i, j|None)

    @property
    def size(self) -> int:
        return (self.par is not None) + (self.pos is not None) + (len(self.trig) > 0) + \
            (len(self.trig) == 3 and self.trig[2] is not None)


def angular_coordinates(model: FormA) -> list[int]:
    """Configuration indices that appear inside a trigonometric function of the kinematics."""
    q = [sym(s) for s in model.configuration]
    inside: set = set()
    for e in model.kinematics:
        for f in e.atoms(sp.sin, sp.cos, sp.tan, sp.cot, sp.sec, sp.csc):
            inside |= f.args[0].free_symbols
    return [i for i, s in enumerate(q) if s in inside]


def _ansatz(n: int, angles: list[int], npar: int) -> list[_Term]:
    pos = [i for i in range(n) if i not in angles]
    trigs: list[tuple] = [()]
    for i in angles:
        trigs += [("sin", i, None), ("cos", i, None)]
    for i, j in itertools.combinations(angles, 2):
        trigs += [("sin", i, j), ("cos", i, j)]
    terms = []
    for par in [None] + list(range(npar)):
        for p in [None] + pos:
            for tr in trigs:
                if p is None and tr == ():
                    continue
                terms.append(_Term(par, p, tr))
        for i in angles:
            terms.append(_Term(par, None, ("a", i)))
    # simple first: fewer factors, then positions before angles, then spec order
    terms.sort(key=lambda t: (t.size, t.par is not None, t.pos is None,
                              -1 if t.pos is None else t.pos, len(t.trig), t.trig))
    return terms


def _term_expr(t: _Term, q, params) -> sp.Expr:
    e = sp.S(1)
    if t.par is not None:
        e *= params[t.par]
    if t.pos is not None:
        e *= q[t.pos]
    if t.trig:
        if t.trig[0] == "a":
            e *= q[t.trig[1]]
        else:
            arg = q[t.trig[1]] - (q[t.trig[2]] if t.trig[2] is not None else 0)
            e *= (sp.sin if t.trig[0] == "sin" else sp.cos)(arg)
    return e


def _term_grad(terms: list[_Term], Q, Pm) -> np.ndarray:
    """d(term)/dq at every point: (points, terms, n)."""
    P, n = Q.shape
    G = np.zeros((P, len(terms), n))
    for k, t in enumerate(terms):
        c = Pm[:, t.par] if t.par is not None else np.ones(P)
        x = Q[:, t.pos] if t.pos is not None else np.ones(P)
        if not t.trig:
            tv, dt = np.ones(P), {}
        elif t.trig[0] == "a":
            tv, dt = Q[:, t.trig[1]], {t.trig[1]: np.ones(P)}
        else:
            i, j = t.trig[1], t.trig[2]
            arg = Q[:, i] - (Q[:, j] if j is not None else 0.0)
            tv = np.sin(arg) if t.trig[0] == "sin" else np.cos(arg)
            d = np.cos(arg) if t.trig[0] == "sin" else -np.sin(arg)
            dt = {i: d} if j is None else {i: d, j: -d}
        if t.pos is not None:
            G[:, k, t.pos] += c * tv
        for i, dv in dt.items():
            G[:, k, i] += c * x * dv
    return G


def _null_rref(A: np.ndarray) -> np.ndarray:
    """Rows: a basis of the null space of A in reduced row echelon form, coefficients
    rounded to simple fractions (a row that does not round is dropped)."""
    if A.shape[0] == 0:
        return np.eye(A.shape[1])
    scale = np.linalg.norm(A, axis=0)
    tiny = scale <= 1e-8 * max(float(scale.max()), 1e-300)
    scale[tiny] = 1.0
    As = A / scale
    As[:, tiny] = 0.0                         # a column that is zero up to rounding
    w, vecs = np.linalg.eigh(As.T @ As)       # squared singular values, ascending
    top = max(float(w[-1]), 1e-300)
    N = (vecs[:, w <= (NULL_TOL ** 2) * top]).T / scale   # back to the unscaled coefficients
    if N.shape[0] == 0:
        return N
    R = N.copy()
    row = 0
    for col in range(R.shape[1]):
        if row == R.shape[0]:
            break
        piv = row + int(np.argmax(np.abs(R[row:, col])))
        if abs(R[piv, col]) < 1e-8:
            continue
        R[[row, piv]] = R[[piv, row]]
        R[row] /= R[row, col]
        for r in range(R.shape[0]):
            if r != row:
                R[r] -= R[r, col] * R[row]
        row += 1
    R = R[:row]
    R[np.abs(R) < 1e-9] = 0.0
    best = np.full(R.shape, np.inf)
    rounded = np.zeros(R.shape)
    for den in range(MAX_DEN, 0, -1):          # the smallest denominator that fits wins
        cand = np.round(R * den) / den
        err = np.abs(cand - R)
        take = err < 1e-6
        rounded[take] = cand[take]
        best[take] = err[take]
    keep = np.all(np.isfinite(best), axis=1)
    return rounded[keep]


def _combination(coef: np.ndarray, terms, q, params) -> sp.Expr:
    e = sp.S(0)
    for c, t in zip(coef, terms):
        if c != 0:
            e += sp.Rational(Fraction(c).limit_denominator(MAX_DEN)) * _term_expr(t, q, params)
    return e


# ---- sampling -----------------------------------------------------------------------------
def _box(model: FormA, unbounded: float):
    names = list(model.configuration)
    lo, hi = np.full(len(names), -unbounded), np.full(len(names), unbounded)
    for name, a, b in model.domain:
        k = names.index(name)
        lo[k], hi[k] = max(a, -unbounded), min(b, unbounded)
    return lo, hi


def _points(model, rng, count, unbounded, params_vary):
    lo, hi = _box(model, unbounded)
    Q = rng.uniform(lo, hi, (count, len(lo)))
    p0 = np.array([v for _, v in model.parameters], dtype=float)
    if params_vary:
        Pm = p0 * rng.uniform(0.7, 1.3, (count, len(p0)))
    else:
        Pm = np.broadcast_to(p0, (count, len(p0))).copy()
    return Q, Pm


def _rank(M: np.ndarray, tol: float = 1e-8) -> int:
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > tol * max(s[0], 1e-300))) if s.size else 0


def _characteristic(Vf: _Fields, Q, Pm, want: int) -> list[np.ndarray]:
    """Per point, a basis (n x want) of the Cauchy characteristic of the codimension-one
    distribution V: vectors X in V with dw(X, Y) = 0 for all Y in V, w the annihilator of V
    (its cofactor vector) and dw by central differences."""
    P, n = Q.shape
    h = 1e-4

    def omega(Qp):
        V = Vf(Qp, Pm)                     # (P, n, n-1)
        out = np.empty((P, n))
        for i in range(n):
            minor = np.delete(V, i, axis=1)
            out[:, i] = (-1) ** i * np.linalg.det(minor)
        return out, V

    w0, V = omega(Q)
    dW = np.zeros((P, n, n))               # dW[:, j, i] = d w_i / d q_j
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        wp, _ = omega(Q + e)
        wm, _ = omega(Q - e)
        wp2, _ = omega(Q + 2 * e)
        wm2, _ = omega(Q - 2 * e)
        dW[:, j, :] = (-wp2 + 8 * wp - 8 * wm + wm2) / (12 * h)
    Om = dW - np.swapaxes(dW, 1, 2)       # (dw)_{ji} = d_j w_i - d_i w_j
    out = []
    for p in range(P):
        M = V[p].T @ Om[p] @ V[p]
        _, s, vt = np.linalg.svd(M)
        out.append(V[p] @ vt[-want:].T if want > 0 else np.zeros((n, 0)))
    return out


# ---- the search ---------------------------------------------------------------------------
@dataclass
class _Budget:
    deadline: float

    def check(self) -> None:
        if time.perf_counter() > self.deadline:
            raise SearchTimeout


def _pairs(g1, g2):
    return [("u1", g1, g2), ("u2", g2, g1), ("u1 + u2", g1 + g2, g1 - g2),
            ("u1 - u2", g1 - g2, g1 + g2)]


def find_chained(model: FormA, budget: float = SEARCH_BUDGET_S) -> FoundTransform:
    """The chained transform of ``model`` found by the construction above, within
    ``budget`` seconds; a SpecError naming the failing condition otherwise."""
    t0 = time.perf_counter()
    bud = _Budget(t0 + budget)
    q, u, g1, g2 = input_fields(model)
    n = len(q)
    params = [sym(p) for p, _ in model.parameters]
    kin_free = set().union(*(e.free_symbols for e in model.kinematics))
    used_par = [k for k, p in enumerate(params) if p in kin_free]
    angles = angular_coordinates(model)
    terms = _ansatz(n, angles, len(params))
    terms = [t for t in terms if t.par is None or t.par in used_par]
    rng = np.random.default_rng(20260525)
    # enough points that the h1 system (n - 2 rows per point for n >= 5) is overdetermined
    per_point = max(1, n - 2) if n >= 5 else 1
    Q, Pm = _points(model, rng, max(N_POINTS, -(-5 * len(terms) // (2 * per_point))), 1.0,
                    True)
    Qs, Pms = _points(model, np.random.default_rng(7), N_SCORE, 2.0, False)
    grads = _term_grad(terms, Q, Pm)             # (P, K, n)
    failures: list[tuple[int, str, str]] = []    # (stage, message, fix)
    found: list[dict] = []
    counter = [0]
    timed_out = False
    growth_any: tuple[int, ...] = ()
    try:
        for label, ga, gb in _pairs(g1, g2):
            bud.check()
            if ga.is_zero_matrix or gb.is_zero_matrix:
                continue
            chain = [gb]
            for _ in range(n - 2):
                chain.append(bracket(ga, chain[-1], q))
            allf = _Fields(q, params, [ga] + chain)
            F = allf(Q, Pm)                       # (P, n, n)
            growth = tuple(_rank(F[0][:, :k]) for k in range(2, n + 1))
            rank = max(_rank(F[p]) for p in range(min(8, Q.shape[0])))
            if len(growth) > len(growth_any) or (growth and growth[-1] > (growth_any or (0,))[-1]):
                growth_any = growth
            if rank < n:
                failures.append((0, f"the system is not controllable in chained form: D0 = "
                                 f"span{{g1, g2, ad_g1 g2, ..., ad_g1^{n - 2} g2}} has rank "
                                 f"{rank} < n = {n} (growth vector {growth}, generator "
                                 f"{label})", "the kinematics must steer every "
                                 "coordinate: drop a coordinate no input moves, or check the "
                                 "kinematics"))
                continue
            _search_generator(model, q, u, g1, g2, ga, gb, chain, label, params, terms,
                              grads, Q, Pm, Qs, Pms, growth, bud, failures, found, counter)
            if any(c["raw_score"] >= 1.0 for c in found) or len(found) >= MAX_FOUND:
                break
    except SearchTimeout:
        timed_out = True
    best = max(found, key=lambda c: c["score"]) if found else None
    if best is None:
        _refuse(model, q, params, g1, g2, Q, Pm, failures, timed_out, counter[0], budget)
    return _finish(model, best, growth_any, time.perf_counter() - t0, counter[0])


def _refuse(model, q, params, g1, g2, Q, Pm, failures, timed_out, tried, budget) -> None:
    """The SpecError of a search that found nothing: over its budget, not controllable
    (rank), or the most advanced stage's failure (D1 or D2 not involutive, no h1, no h2)."""
    if timed_out:
        raise SpecError("model.chained", f"no chained transform found within the search "
                        f"budget of {budget:g} s ({tried} candidates tried)",
                        "give model.chained.state (x1..xn as functions of q)") from None
    if failures and all(f[0] == 0 for f in failures):
        _refuse_rank(model, q, params, g1, g2, Q, Pm, failures)
    failures.sort(key=lambda f: -f[0])
    if failures:
        _, message, fix = failures[0]
        raise SpecError("model.kinematics", message, fix)
    raise SpecError("model.chained", "no first integral h1, h2 found within the search",
                    "give model.chained.state (x1..xn as functions of q)")


def _search_generator(model, q, u, g1, g2, ga, gb, chain, label, params, terms, grads, Q, Pm,
                      Qs, Pms, growth, bud, failures, out, counter):
    """Candidates with ``ga`` as the generator, appended to ``out`` (so that a timeout keeps
    them); ``counter[0]`` counts the h1 tried."""
    n = len(q)
    start = len(out)
    Vf = _Fields(q, params, [ga] + chain[:n - 2])       # V = span{ga, gb, .., ad^(n-3) gb}
    V = Vf(Q, Pm)                                        # (P, n, n-1)
    N1 = _h1_space(Vf, V, grads, Q, Pm, n, bud)
    if N1.shape[0] == 0:
        failures.append((1, f"no first integral h1 of D1 found in the search (generator "
                         f"{label})", "give model.chained.state (x1..xn as functions of q)"))
        return
    scored = _h1_candidates(model, q, terms, grads, Vf, V, N1, Pm)
    tried, found_h2 = 0, False
    for c1 in scored[:MAX_H1]:
        bud.check()
        tried += 1
        counter[0] += 1
        for c2 in _h2_for(c1, grads, V, N1):
            found_h2 = True
            h1 = _combination(c1, terms, q, params)
            h2 = _combination(c2, terms, q, params)
            cand = _build(model, q, u, g1, g2, ga, gb, h1, h2, label, params, Qs, Pms, bud)
            if cand is not None:
                cand["growth"] = growth
                out.append(cand)
                if cand["raw_score"] >= 1.0 or len(out) >= MAX_FOUND:
                    return
    if len(out) == start:
        bud.check()
        failures.append(_generator_failure(q, params, chain, Q, Pm, label, tried, found_h2))


def _h1_space(Vf, V, grads, Q, Pm, n, bud) -> np.ndarray:
    """The ansatz coefficients of the first integrals h1 of D1 (rows): dh1 annihilates gb
    and, for n >= 5, the characteristic of V."""
    rows = [np.einsum("pkn,pn->pk", grads, V[:, :, 1])]
    if n >= 5:
        char = _characteristic(Vf, Q, Pm, n - 3)
        for k in range(n - 3):
            W = np.stack([c[:, k] for c in char])
            rows.append(np.einsum("pkn,pn->pk", grads, W))
    bud.check()
    return _null_rref(np.concatenate(rows, axis=0))


def _h1_candidates(model, q, terms, grads, Vf, V, N1, Pm) -> list[np.ndarray]:
    """The h1 to try, best first: the null-space functions, then position-like ones plus
    or minus another; those with L_ga h1 = 0 dropped, those regular at the nominal point
    and with fewer terms first."""
    base = list(N1)
    has_pos = [any(c != 0 and terms[k].pos is not None for k, c in enumerate(r)) for r in base]
    # a function times a parameter is no new h1 (it only scales one): such a function
    # enters only as the correction of a position-like one (X - d1 cos(theta1))
    scaled = [all(terms[k].par is not None for k, c in enumerate(r) if c != 0) for r in base]
    cands = [r for r, sc in zip(base, scaled) if not sc]
    for i, r in enumerate(base):
        if not has_pos[i]:
            continue
        for j, s in enumerate(base):
            if j != i and not has_pos[j] and not scaled[i]:
                cands += [r + s, r - s]
    LA = np.einsum("pkn,pn->pk", grads, V[:, :, 0])      # L_ga of every term
    lo, hi = _box(model, 1.0)
    nominal = np.where((lo <= 0) & (hi >= 0), 0.0, (lo + hi) / 2)
    gn = _term_grad(terms, nominal[None, :], Pm[:1] * 0 + np.array(
        [v for _, v in model.parameters], dtype=float))[0]     # (K, n)
    gan = Vf(nominal[None, :], Pm[:1] * 0 + np.array([v for _, v in model.parameters],
                                                     dtype=float))[0][:, 0]
    scored = []
    for c in cands[:max(MAX_H1, len(base))]:
        lg = LA @ c
        if np.max(np.abs(lg)) < 1e-9:
            continue
        reg = abs(float(gn.T @ c @ gan)) > 1e-9
        scored.append((not reg, int(np.count_nonzero(c)), len(scored), c))
    scored.sort(key=lambda s: s[:3])
    return [s[3] for s in scored]


def _h2_for(c1, grads, V, N1):
    """The h2 (ansatz coefficients) that go with h1 = ``c1``: first integrals of
    D2 = V ∩ ker dh1, independent of h1."""
    P = V.shape[0]
    dh1 = np.einsum("pkn,k->pn", grads, c1)               # (P, n)
    rows2 = []
    for p in range(P):
        a = dh1[p] @ V[p]                                # (n-1,)
        _, _, vt = np.linalg.svd(a[None, :])
        K = V[p] @ vt[1:].T                              # V ∩ ker dh1: (n, n-2)
        rows2.append(grads[p] @ K)                       # (K, n-2)
    # h2 is a first integral of D2, which holds gb and the characteristic: h2 is in
    # the span of N1's functions
    A2 = np.concatenate([r.T for r in rows2], axis=0) @ N1.T
    N2 = _null_rref(A2) @ N1
    for c2 in N2[:MAX_H2 + 2]:
        dh2 = np.einsum("pkn,k->pn", grads, c2)
        if min(_rank(np.stack([dh1[p], dh2[p]])) for p in range(4)) < 2:
            continue
        yield c2


def _generator_failure(q, params, chain, Q, Pm, label, tried, found_h2):
    """Why no transform was found with this generator, (stage, message, fix): D1 or D2
    not involutive (checked on the raw distributions), or no h2 found."""
    n = len(q)
    d1 = _involutive(q, params, chain, Q, Pm, "D1")
    d2 = _involutive(q, params, chain[:n - 2], Q, Pm, "D2") if n >= 4 else None
    if d1 is not None and not found_h2:
        return (2, f"no chained form with {label} as the generator: {d1}",
                "a robot of chained form has D1 involutive for one generator; "
                "check the kinematics, or give model.chained.state")
    if d2 is not None and not found_h2:
        return (2, f"no chained form with {label} as the generator: {d2}",
                "check the kinematics, or give model.chained.state")
    return (1, f"no first integral h2 of D2 found in the search (generator "
            f"{label}, {tried} candidates h1)",
            "give model.chained.state (x1..xn as functions of q)")


def lie_growth(q, params, g1, g2, Q, Pm) -> tuple[int, ...]:
    """The growth vector of the Lie algebra filtration L1 = span{g1, g2},
    L(k+1) = L(k) + [L1, L(k)] (ranks at a sample point); full rank n means controllable."""
    n = len(q)
    level, fields, growth = [g1, g2], [g1, g2], []
    for _ in range(n):
        F = _Fields(q, params, fields)(Q[:3], Pm[:3])
        growth.append(max(_rank(F[p]) for p in range(F.shape[0])))
        if growth[-1] >= n or (len(growth) > 1 and growth[-1] == growth[-2]):
            break
        new = []
        for g in (g1, g2):
            for f in level:
                b = bracket(g, f, q)
                if not b.is_zero_matrix:
                    new.append(b)
        # keep the brackets that raise the rank
        keep: list = []

        def rank_of(fs):
            F = _Fields(q, params, fs)(Q[:3], Pm[:3])
            return max(_rank(F[p]) for p in range(F.shape[0]))
        current = growth[-1]
        for b in new:
            r = rank_of(fields + keep + [b])
            if r > current:
                keep.append(b)
                current = r
        if not keep:
            growth.append(growth[-1])
            break
        fields += keep
        level = keep
    return tuple(growth)


def _refuse_rank(model, q, params, g1, g2, Q, Pm, failures) -> None:
    """Every generator left D0 short of rank n: not controllable when the Lie brackets do
    not span R^n either; else no chained form, named by the first bracket that leaves D1
    (with u1 as the generator)."""
    n = len(q)
    growth = lie_growth(q, params, g1, g2, Q, Pm)
    if growth[-1] < n:
        raise SpecError("model.kinematics", f"the system is not controllable: the Lie "
                        f"brackets of g1, g2 span {growth[-1]} of n = {n} directions (growth "
                        f"vector {growth}), so D0 has rank {growth[-1]} < n",
                        "the kinematics must steer every coordinate: drop a coordinate no "
                        "input moves, or check the kinematics")
    chain = [g2]
    for _ in range(n - 2):
        chain.append(bracket(g1, chain[-1], q))
    d1 = _involutive(q, params, chain, Q, Pm, "D1")
    if d1 is not None:
        raise SpecError("model.kinematics", f"no chained form: with u1 as the generator {d1} "
                        f"(and no input combination gives D0 of rank n: growth vector "
                        f"{growth})", "a system of chained form has growth vector (2, 3, "
                        f"..., {n}); check the kinematics, or give model.chained.state")


def _involutive(q, params, fields, Q, Pm, name) -> str | None:
    """None when span(fields) is involutive at the sample points; else which bracket of
    which two fields leaves it."""
    k = len(fields)
    labels = ["g2"] + [f"ad_g1{'' if i == 1 else '^' + str(i)} g2" for i in range(1, k)]
    F = _Fields(q, params, fields)(Q[:6], Pm[:6])
    for i, j in itertools.combinations(range(k), 2):
        b = _Fields(q, params, [bracket(fields[i], fields[j], q)])(Q[:6], Pm[:6])
        for p in range(F.shape[0]):
            if _rank(np.concatenate([F[p], b[p]], axis=1), 1e-7) > _rank(F[p], 1e-7):
                span = ", ".join(labels)
                return (f"{name} = span{{{span}}} is not involutive: [{labels[i]}, "
                        f"{labels[j]}] leaves it")
    return None


#: Expressions up to this many operations are simplified (``simplify_quick``); larger ones
#: are left as derived (correct, only longer: its cost grows fast with the size).
TIDY_MAX_OPS = 400


def _tidy(e: sp.Expr) -> sp.Expr:
    return simplify_quick(e) if sp.count_ops(e) <= TIDY_MAX_OPS else e


def _lie(f: sp.Matrix, e: sp.Expr, q) -> sp.Expr:
    return sum((sp.diff(e, qq) * f[i] for i, qq in enumerate(q)), sp.S(0))


def relative_angles(model: FormA, q):
    """(p, fwd, back): coordinates p in which every angle difference q_i - q_j of the
    kinematics is one coordinate (q_i is replaced by a_i = q_i - q_j), the substitution
    q -> p and back. The Lie derivatives of a trailer's chain stay short in p: cos(theta)
    of a tractor is cos(a + theta1) there, which expands into products the reduction
    modulo sin^2 + cos^2 = 1 can cancel."""
    pairs = []
    for e in model.kinematics:
        for f in e.atoms(sp.sin, sp.cos, sp.tan):
            arg = f.args[0]
            terms = sp.Add.make_args(arg)
            if len(terms) == 2 and all(t.is_Symbol or (-t).is_Symbol for t in terms):
                pos = [t for t in terms if t.is_Symbol]
                neg = [-t for t in terms if not t.is_Symbol]
                if len(pos) == 1 and len(neg) == 1 and pos[0] in q and neg[0] in q:
                    pairs.append((pos[0], neg[0]))
    rel: dict = {}
    for i, j in sorted(set(pairs), key=lambda ij: (q.index(ij[0]), q.index(ij[1]))):
        if i in rel or j == i:
            continue
        # no cycle: j must not depend on i through rel
        k, seen = j, set()
        while k in rel and k not in seen:
            seen.add(k)
            k = rel[k][1]
        if k == i:
            continue
        rel[i] = (sp.Dummy(f"a_{i}", real=True), j)
    if not rel:
        return list(q), {}, {}

    def expand(s):
        return rel[s][0] + expand(rel[s][1]) if s in rel else s
    fwd = {s: expand(s) for s in rel}
    back = {a: s - j for s, (a, j) in rel.items()}
    p = [rel[s][0] if s in rel else s for s in q]
    return p, fwd, back


def _in_p(g: sp.Matrix, q, p, fwd, back) -> sp.Matrix:
    """The components of the vector field g (in q) in the coordinates p."""
    if not fwd:
        return g
    pq = sp.Matrix([e.xreplace(back) for e in p])
    return (pq.jacobian(q) * g).applyfunc(lambda e: _tidy(e.xreplace(fwd)))


def _build(model, q, u, g1, g2, ga, gb, h1, h2, label, params, Qs, Pms, bud):
    """The transform from (h1, h2), checked numerically; its regularity score over the
    domain; None when it is not of chained form."""
    maps = _chain_maps(model, q, g1, g2, ga, h1, h2, bud)
    if maps is None:
        return None
    x, S, Lh1, gh = maps
    v1 = S[0, 0] * u[0] + S[0, 1] * u[1]
    v2 = S[1, 0] * u[0] + S[1, 1] * u[1]
    J = sp.Matrix(x).jacobian(q)
    bud.check()
    score = _chain_score(x, J, S, Lh1, g1, g2, list(q) + list(params), Qs, Pms)
    if score is None:
        return None
    size = sum(sp.count_ops(e) for e in x)
    return {"x": tuple(x), "v": (v1, v2), "h1": h1, "h2": h2, "label": label, "L": Lh1,
            "score": score - 1e-6 * size, "raw_score": score, "S": S, "J": J, "gh": gh,
            "ga": ga, "gb": gb}


def _chain_maps(model, q, g1, g2, ga, h1, h2, bud):
    """(x, S, L_ga h1, ga / L_ga h1) of (h1, h2), None when L_ga h1 = 0. The chain
    x(k-1) = L_g^1 x(k) is differentiated in the coordinates of ``relative_angles`` and
    written back in q."""
    n = len(q)
    p, fwd, back = relative_angles(model, list(q))
    gaP, g1P, g2P = (_in_p(g, q, p, fwd, back) for g in (ga, g1, g2))
    H1, H2 = (_tidy(h.xreplace(fwd)) if fwd else h for h in (h1, h2))
    LhP = _tidy(_lie(gaP, H1, p))
    if LhP == 0:
        return None
    gh = (gaP / LhP).applyfunc(_tidy)
    xP = [None] * n
    xP[0], xP[n - 1] = H1, H2
    for k in range(n - 1, 1, -1):
        bud.check()
        xP[k - 1] = _tidy(_lie(gh, xP[k], p))
    bud.check()
    sP = [_tidy(_lie(g1P, H1, p)), _tidy(_lie(g2P, H1, p)), _tidy(_lie(g1P, xP[1], p)),
          _tidy(_lie(g2P, xP[1], p))]
    to_q = (lambda e: e.xreplace(back)) if back else (lambda e: e)
    x = [h1] + [to_q(e) for e in xP[1:n - 1]] + [h2]
    S = sp.Matrix(2, 2, [to_q(e) for e in sP])
    return x, S, to_q(LhP), gh.applyfunc(to_q)


def _chain_score(x, J, S, Lh1, g1, g2, args, Qs, Pms) -> float | None:
    """The share of the sample points ``Qs`` where the transform is regular (dx/dq, S and
    L_ga h1 nonzero and of one sign); None when it is not of chained form there:
    dx_k . g = x_(k-1) dx_1 . g for k >= 3 and both fields."""
    n = len(x)
    fx = sp.lambdify(args, [*x, *J, *S, Lh1, *g1, *g2], "numpy", cse=True)
    with np.errstate(all="ignore"):
        vals = fx(*Qs.T, *Pms.T)
    P = Qs.shape[0]
    vals = [np.broadcast_to(np.asarray(v, dtype=float), (P,)) for v in vals]
    X = np.stack(vals[:n], 1)
    Jm = np.stack(vals[n:n + n * n], 1).reshape(P, n, n)
    Sm = np.stack(vals[n + n * n:n + n * n + 4], 1).reshape(P, 2, 2)
    L = vals[n + n * n + 4]
    G1 = np.stack(vals[n + n * n + 5:n + n * n + 5 + n], 1)
    G2 = np.stack(vals[n + n * n + 5 + n:], 1)
    ok = np.all(np.isfinite(Jm), axis=(1, 2)) & np.isfinite(L)
    resid = 0.0
    for G in (G1, G2):
        dx = np.einsum("pij,pj->pi", Jm, G)
        r = dx[:, 2:] - X[:, 1:-1] * dx[:, :1]
        sc = 1 + np.abs(dx[:, 2:]) + np.abs(X[:, 1:-1] * dx[:, :1])
        with np.errstate(all="ignore"):
            rr = np.where(ok[:, None], np.abs(r) / sc, 0.0)
        resid = max(resid, float(np.max(rr)) if rr.size else 0.0)
    if not np.any(ok) or resid > 1e-7:
        return None
    detJ = np.linalg.det(np.where(ok[:, None, None], Jm, 1.0))
    detS = np.linalg.det(np.where(ok[:, None, None], Sm, 1.0))
    sign = lambda a: np.sign(a[0]) if a.size else 0  # noqa: E731
    regular = ok & (np.abs(detJ) > 1e-9) & (np.abs(detS) > 1e-9) & (np.abs(L) > 1e-9)
    regular &= (np.sign(detJ) == sign(detJ)) & (np.sign(detS) == sign(detS)) & \
        (np.sign(L) == sign(L))
    return float(np.mean(regular))


def _finish(model, best, growth, seconds, tried) -> FoundTransform:
    q = [sym(s) for s in model.configuration]
    params = [sym(p) for p, _ in model.parameters]
    n = len(q)
    d1f, d2f = _distribution_figures(model, q, params, best)
    frac = best["raw_score"]
    figure = (f"regular at {frac:.0%} of {N_SCORE} points of the domain"
              + ("" if model.domain else " (no model.domain: coordinates in [-2, 2])"))
    singular = ""
    proposed: tuple = ()
    if frac < 1.0:
        singular, proposed = _singular_report(model, best)
    tans = {sp.sin(a) / sp.cos(a): sp.tan(a) for e in best["x"] for a in
            [t.args[0] for t in e.atoms(sp.sin)]}
    best["x"] = tuple(e.subs(tans) if tans else e for e in best["x"])
    if frac < 1.0 and model.domain:
        raise SpecError("model.domain", f"the chained transform found ({best['label']} the "
                        f"generator, x1 = {best['h1']}, x{n} = {best['h2']}) is singular "
                        f"inside model.domain: {singular or 'L_g1 h1, det dx/dq or det S '}"
                        f"{'' if singular else 'vanishes there'}",
                        "shrink model.domain" + (f" to {_domain_text(proposed)}" if proposed
                                                 else "") + ", or give model.chained.state")
    return FoundTransform(best["x"], best["v"], best["label"], best["h1"], best["h2"],
                          tuple(best.get("growth", growth)), d1f, d2f, figure, singular,
                          proposed, seconds, tried)


def _distribution_figures(model, q, params, best) -> tuple[str, str]:
    """Ranks of D1 = D0 ∩ ker dh1 and D2 = V ∩ ker dh1 at sample points and how far dh2
    is from annihilating D2: D1 is the kernel of the exact form dh1 and D2 that of dh1 and
    dh2, so both are involutive (Frobenius) where their ranks are n - 1 and n - 2."""
    n = len(q)
    ga, gb = best["ga"], best["gb"]
    chain = [gb]
    for _ in range(n - 2):
        chain.append(bracket(ga, chain[-1], q))
    Q, Pm = _points(model, np.random.default_rng(11), 16, 1.0, False)
    F = _Fields(q, params, [ga] + chain)(Q, Pm)             # (P, n, n)
    dh = sp.lambdify(list(q) + list(params), [sp.diff(best[k], s) for k in ("h1", "h2")
                                               for s in q], "numpy")
    with np.errstate(all="ignore"):
        vals = dh(*Q.T, *Pm.T)
    D = np.stack([np.broadcast_to(np.asarray(v, dtype=float), (Q.shape[0],))
                  for v in vals], 1).reshape(Q.shape[0], 2, n)
    r1 = r2 = 10 ** 9
    worst = 0.0
    for p in range(Q.shape[0]):
        for k, cols in ((1, n), (2, n - 1)):
            V = F[p][:, :cols]
            a = D[p, 0] @ V
            _, _, vt = np.linalg.svd(a[None, :])
            K = V @ vt[1:].T
            rk = _rank(K)
            if k == 1:
                r1 = min(r1, rk)
            else:
                r2 = min(r2, rk)
                sc = np.linalg.norm(D[p, 1]) * np.linalg.norm(K, axis=0).max() + 1e-300
                worst = max(worst, float(np.max(np.abs(D[p, 1] @ K)) / sc))
    d1 = (f"involutive: D1 = ker dh1, rank {r1} = n - 1 at every sample point"
          if r1 == n - 1 else f"D1 = span{{g2, ..., ad^{n - 2} g2}} has rank {r1} < n - 1")
    d2 = (f"involutive: D2 = ker dh1 ∩ ker dh2, rank {r2} = n - 2, max |dh2.D2| = "
          f"{worst:.1e}" if r2 == n - 2 and worst < 1e-6 else
          f"D2 = span{{g2, ..., ad^{n - 3} g2}} has rank {r2}, |dh2.D2| = {worst:.1e}")
    return d1, d2


def _domain_text(domain) -> str:
    return "{" + ", ".join(f"{k}: [{lo:g}, {hi:g}]" for k, lo, hi in domain) + "}"


def _singular_report(model, best):
    """Where L_g1 h1, det dx/dq or det S vanish or change sign, along each coordinate from
    the nominal point, and a domain that excludes it (90 % of the distance, rounded down)."""
    q = [sym(s) for s in model.configuration]
    params = [sym(p) for p, _ in model.parameters]
    p0 = [v for _, v in model.parameters]
    exprs = [best["L"], best["J"].det(), best["S"].det()]
    f = sp.lambdify(q + params, exprs, "numpy")
    n = len(q)
    lo, hi = _box(model, 1e9)
    nominal = np.where((lo <= 0) & (hi >= 0), 0.0, (lo + hi) / 2)
    base = [float(np.asarray(v)) for v in f(*nominal, *p0)]
    proposed = []
    notes = []
    for i in range(n):
        lim = []
        for sgn in (-1, 1):
            ts = np.linspace(0, 4.0, 801)[1:]
            pts = np.repeat(nominal[None, :], ts.size, 0)
            pts[:, i] += sgn * ts
            with np.errstate(all="ignore"):
                vals = [np.broadcast_to(np.asarray(v, dtype=float), ts.shape)
                        for v in f(*pts.T, *p0)]
            bad = np.zeros(ts.size, bool)
            for v, b in zip(vals, base):
                bad |= ~np.isfinite(v) | (np.sign(v) != np.sign(b)) | (np.abs(v) < 1e-9) \
                    | (np.abs(v) > 1e6 * (1 + abs(b)))          # a pole between two samples
            k = int(np.argmax(bad)) if bad.any() else -1
            lim.append(ts[k] if k >= 0 else None)
        if any(x is not None for x in lim):
            a = min(x for x in lim if x is not None)
            notes.append(f"{q[i]} = {nominal[i] + a:.3g}" if lim[1] == a
                         else f"{q[i]} = {nominal[i] - a:.3g}")
            r = np.floor(0.9 * a / 0.05) * 0.05
            proposed.append((str(q[i]), round(float(nominal[i] - r), 4),
                             round(float(nominal[i] + r), 4)))
    text = ("L_g1 h1, det dx/dq or det S vanishes or has a pole at " + ", ".join(notes)
            if notes else "")
    return text, tuple(proposed)
