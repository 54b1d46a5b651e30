"""The symbolic derivation: group axioms, transverse functions, z' identity, dynamics."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from chainsym.model.symbols import chained_symbols, sym
from chainsym.derivation import group
from chainsym.derivation.derive import derive
from chainsym.derivation.dynamics import velocity_to_chained
from chainsym.derivation.numeric import max_abs_at_random, simplify_quick
from chainsym.derivation.transversality import check_transversality
from chainsym.derivation.transverse import M_z, derive_transverse, transverse_function, z_map


def _num(expr, syms, vals):
    return np.array(sp.lambdify(syms, expr, "numpy")(*vals), dtype=float)


@pytest.mark.parametrize("n", [3, 4, 5, 6])
def test_group_axioms_and_left_invariance(n):
    x, y, w = (chained_symbols(n, p) for p in "xyw")
    rng = np.random.default_rng(n)
    vals = rng.uniform(-1.5, 1.5, 3 * n)
    allsyms = list(x) + list(y) + list(w)
    ev = lambda e: _num(e, allsyms, vals).ravel()   # noqa: E731
    # associativity, identity, inverse
    assert np.allclose(ev(group.product(group.product(x, y), w)),
                       ev(group.product(x, group.product(y, w))), atol=1e-12)
    assert np.allclose(ev(group.product(x, group.identity(n))), ev(sp.Matrix(x)))
    assert np.allclose(ev(group.product(group.identity(n), x)), ev(sp.Matrix(x)))
    assert np.allclose(ev(group.product(x, group.inverse(x))), 0, atol=1e-12)
    assert np.allclose(ev(group.product(group.inverse(x), x)), 0, atol=1e-12)
    # dl and dr are the Jacobians of the product
    p = group.product(x, y)
    assert max_abs_at_random(p.jacobian(y) - group.dl(x, y), allsyms) < 1e-12
    assert max_abs_at_random(p.jacobian(x) - group.dr(y), allsyms) < 1e-12
    # g1, g2 are left-invariant: dl_x(y) g_i(y) = g_i(x . y)
    for g in (lambda v: group.g1(v), lambda v: group.g2(n)):
        lhs = group.dl(x, y) * g(list(y))
        rhs = g(list(p))
        assert max_abs_at_random(lhs - rhs, allsyms) < 1e-12
    # dilation is an automorphism; exp(c1 X1 + c2 X2) for n = 3 is eq. (40)'s construction
    s = sym("s")
    lhs = group.dilation(s, group.product(x, y))
    rhs = group.product(group.dilation(s, x), group.dilation(s, y))
    assert max_abs_at_random(lhs - rhs, allsyms + [s]) < 1e-12


def test_exp_is_the_flow_of_the_left_invariant_field():
    """exp(c) equals the time-1 flow from 0 of c1 g1 + sum_j cj e_j (checked numerically)."""
    from scipy.integrate import solve_ivp
    n = 5
    c = np.array([0.7, -0.4, 0.3, 0.2, -0.5])

    def rhs(_, x):
        g1 = np.r_[1.0, 0.0, x[1:-1]]
        return c[0] * g1 + np.r_[0.0, c[1:]]
    sol = solve_ivp(rhs, (0, 1), np.zeros(n), rtol=1e-12, atol=1e-14)
    ex = np.array(group.exp(list(sp.Float(v) for v in c)), dtype=float).ravel()
    assert np.allclose(sol.y[:, -1], ex, atol=1e-10)


def test_f_n3_is_eq40_and_det_G_constant():
    tr = derive_transverse(3)
    b, e = tr.beta[0], tr.eps[0]
    eq40 = sp.Matrix([e * sp.sin(b), e * sp.cos(b), e ** 2 / 4 * sp.sin(2 * b)])
    assert sp.simplify(tr.f - eq40) == sp.zeros(3, 1)
    assert sp.simplify(tr.det_G + e ** 2 / 2) == 0
    # eq. (41): df/dbeta
    assert sp.simplify(tr.df_dbeta - sp.Matrix([e * sp.cos(b), -e * sp.sin(b),
                                                e ** 2 / 2 * sp.cos(2 * b)])) == sp.zeros(3, 1)


def test_f_n4_closed_form_and_threshold():
    tr = derive_transverse(4)
    (b1, b2), (e1, e2) = tr.beta, tr.eps
    closed = sp.Matrix([
        e1 * sp.sin(b1) + e2 * sp.sin(b2),
        e1 * sp.cos(b1),
        e2 * sp.cos(b2) + e1 ** 2 / 4 * sp.sin(2 * b1),
        e2 ** 2 / 4 * sp.sin(2 * b2) + e1 * e2 * sp.sin(b1) * sp.cos(b2)
        + e1 ** 3 / 6 * sp.sin(b1) ** 2 * sp.cos(b1)])
    assert max_abs_at_random(tr.f - closed, list(tr.beta) + list(tr.eps)) < 1e-13
    det = (e1 ** 2 * e2 / 4) * (e2 + sp.Rational(4, 3) * e1 * sp.sin(b1) * sp.sin(b2)
                                + sp.Rational(1, 3) * e1 ** 2 * sp.sin(b1) * sp.cos(b1) * sp.cos(b2))
    assert max_abs_at_random(tr.det_G - det, list(tr.beta) + list(tr.eps)) < 1e-13
    assert not check_transversality(tr, (0.1, 0.13)).transverse
    assert check_transversality(tr, (0.1, 0.14)).transverse


def test_reversed_product_is_not_transverse_for_n4():
    """docs/math.md, section 3: the order matters; F_1 . F_2 is not transverse where F_2 . F_1 is."""
    from chainsym.derivation.transverse import factor
    tr = derive_transverse(4)
    (b1, b2), (e1, e2) = tr.beta, tr.eps
    rev = group.product(factor(4, 1, b1, e1), factor(4, 2, b2, e2))
    G = group.g1(list(rev)).row_join(group.g2(4)).row_join(rev.jacobian(tr.beta))
    fn = sp.lambdify([b1, b2, e1, e2], G.det(), "numpy")
    B1, B2 = np.meshgrid(np.linspace(0, 2 * np.pi, 361), np.linspace(0, 2 * np.pi, 361))
    vals = fn(B1, B2, 0.1, 0.3)
    assert vals.min() < 0 < vals.max()            # changes sign: not transverse
    assert check_transversality(tr, (0.1, 0.3)).transverse


def test_n5_transversality_figure():
    tr = derive_transverse(5)
    r = check_transversality(tr, (0.3, 0.6, 1.2))
    assert r.transverse and r.min_abs_det == pytest.approx(5 / 3 * 0.3 ** 6, rel=1e-6)
    assert not check_transversality(tr, (0.1, 0.15, 0.225)).transverse


@pytest.mark.parametrize("n", [3, 4, 5])
def test_z_dot_identity_against_finite_differences(n):
    """z' = M_z G [v1, v2, -beta'] along the chained system (docs/math.md, section 4)."""
    tr = derive_transverse(n)
    x = chained_symbols(n)
    z = z_map(x, tr.f)
    zs = chained_symbols(n, "z")
    chi = M_z(zs, tr.f).subs(dict(zip(zs, z))) * tr.G
    syms = list(x) + list(tr.beta) + list(tr.eps)
    zf = sp.lambdify(syms, z, "numpy")
    chif = sp.lambdify(syms, chi, "numpy")
    rng = np.random.default_rng(n)
    eps = [0.3 * 2 ** k for k in range(n - 2)]
    x0, b0 = rng.uniform(-1, 1, n), rng.uniform(-3, 3, n - 2)
    v, bd = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, n - 2)

    def state(t):
        # integrate the unperturbed chained system with constant v exactly (RK4, tiny step)
        xx = x0.copy()
        h = t / 200
        f = lambda xv: np.r_[v[0], v[1], v[0] * xv[1:-1]]   # noqa: E731
        for _ in range(200):
            k1 = f(xx); k2 = f(xx + h / 2 * k1); k3 = f(xx + h / 2 * k2); k4 = f(xx + h * k3)
            xx = xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return xx, b0 + bd * t
    h = 1e-5
    zp = np.array(zf(*state(h)[0], *state(h)[1], *eps), dtype=float).ravel()
    zm = np.array(zf(*state(-h)[0], *state(-h)[1], *eps), dtype=float).ravel()
    fd = (zp - zm) / (2 * h)
    pred = np.array(chif(*x0, *b0, *eps), dtype=float) @ np.r_[v, -bd]
    assert np.allclose(fd, pred, atol=1e-7)


def test_paper_B_tilde_is_corrected(paper_spec):
    q = derive(paper_spec, transversality=False).quantities()
    x3, L, R = sym("x3"), sym("L"), sym("R")
    right = sp.Matrix([[x3 - L, x3 + L], [1, 1]]) / R
    report = sp.Matrix([[x3 + L, x3 - L], [1, 1]]) / R
    assert sp.simplify(q["B_tilde"] - right) == sp.zeros(2, 2)
    assert sp.simplify(q["B_tilde"] - report) != sp.zeros(2, 2)
    m, I, dx3 = sym("m"), sym("I"), sym("dx3")
    assert sp.simplify(q["M_tilde"] - sp.Matrix([[I + m * x3 ** 2, m * x3], [m * x3, m]])) == sp.zeros(2, 2)
    assert sp.simplify(q["C_tilde"] - sp.Matrix([[m * x3 * dx3, 0], [m * dx3, 0]])) == sp.zeros(2, 2)
    assert sp.simplify(q["T"] - sp.Matrix([[x3, 1], [-1, 0]])) == sp.zeros(2, 2)
    assert sp.simplify(q["phi"] - sp.Matrix([0, 0, -sym("P")])) == sp.zeros(3, 1)


def test_properties_1_and_2_at_random_states(paper_spec):
    d = derive(paper_spec, transversality=False)
    ct, dyn = d.chained, d.dynamics
    sub = velocity_to_chained(ct, dyn)
    Mt, Ct, Y = (sp.Matrix(getattr(dyn, k)).subs(sub) for k in ("M_tilde", "C_tilde", "Y"))
    x = chained_symbols(3)
    dx = [sym(f"dx{i}") for i in (1, 2, 3)]
    dM = sum((Mt.diff(xi) * dxi for xi, dxi in zip(x, dx)), sp.zeros(2, 2))
    N = dM - 2 * Ct
    syms = list(x) + dx + [sym("m"), sym("I")]
    assert max_abs_at_random(N + N.T, syms, samples=50) < 1e-12          # Property 1
    xi, dxi, a = sp.Matrix(dyn.xi), sp.Matrix(dyn.dxi), sp.Matrix(dyn.a)
    lhs = Mt * dxi + Ct * xi
    assert max_abs_at_random(lhs - Y * a, syms + list(xi) + list(dxi), samples=50) < 1e-12
    Y_math = sp.Matrix([[x[2] ** 2 * dxi[0] + x[2] * dxi[1] + x[2] * dx[2] * xi[0], dxi[0]],
                        [x[2] * dxi[0] + dxi[1] + dx[2] * xi[0], 0]])
    assert sp.simplify(Y - Y_math) == sp.zeros(2, 2)


def test_simplify_quick_is_exact():
    a, b = sym("a"), sym("b")
    e = (a * sp.cos(b) + sp.sin(b)) * sp.cos(b) + (a * sp.sin(b) - sp.cos(b)) * sp.sin(b) + sp.sin(2 * b)
    s = simplify_quick(e)
    assert sp.simplify(s - e) == 0
    assert s == a + 2 * sp.sin(b) * sp.cos(b)
