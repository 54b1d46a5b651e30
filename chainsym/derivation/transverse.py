"""Transverse functions f(beta) for the chained system (docs/math.md, section 3, Lemma 1).

n = 3: f = exp(eps (sin b X1 + cos b X2)) = (eps sin b, eps cos b, eps^2/4 sin 2b), eq. (40).
n > 3: f = F_{n-2}(b_{n-2}) . ... . F_1(b_1) with F_k = exp(eps_k (sin b_k X1 + cos b_k X_{k+1})).
The order of the product matters (F_1 . F_2 is not transverse for n = 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..model.symbols import beta_symbols, eps_symbols
from . import group
from .numeric import simplify_quick

#: Largest n for which G^{-1} is formed symbolically; above it the emitted code solves.
CLOSED_FORM_INVERSE_MAX_N = 3


def factor(n: int, k: int, b: sp.Expr, e: sp.Expr) -> sp.Matrix:
    """F_k(b) = exp(e (sin b X1 + cos b X_{k+1})), k = 1..n-2."""
    c = [0] * n
    c[0] = e * sp.sin(b)
    c[k] = e * sp.cos(b)
    return group.exp(c)


def transverse_function(n: int, beta=None, eps=None) -> sp.Matrix:
    beta = beta_symbols(n) if beta is None else beta
    eps = eps_symbols(n) if eps is None else eps
    if n == 3:
        b, e = beta[0], eps[0]
        # eq. (40), written with sin 2b as the report does
        return sp.Matrix([e * sp.sin(b), e * sp.cos(b), e ** 2 / 4 * sp.sin(2 * b)])
    f = factor(n, 1, beta[0], eps[0])
    for k in range(2, n - 1):
        f = group.product(factor(n, k, beta[k - 1], eps[k - 1]), f)
    return sp.Matrix([sp.expand(sp.expand_trig(c)) for c in f])


@dataclass(frozen=True)
class Transverse:
    """f, df/dbeta, G = [g1(f), g2(f), df/dbeta] and what the laws need of them."""

    n: int
    beta: tuple[sp.Symbol, ...]
    eps: tuple[sp.Symbol, ...]
    f: sp.ImmutableMatrix
    df_dbeta: sp.ImmutableMatrix
    G: sp.ImmutableMatrix
    det_G: sp.Expr | None                  # None: evaluated numerically (n > 4)
    G_inv: sp.ImmutableMatrix | None       # None: solved numerically in the emitted code


def derive_transverse(n: int) -> Transverse:
    beta, eps = beta_symbols(n), eps_symbols(n)
    f = transverse_function(n, beta, eps)
    df = f.jacobian(beta)
    G = group.g1(list(f)).row_join(group.g2(n)).row_join(df)
    # det G in closed form is cheap up to n = 4; beyond, it is evaluated numerically
    det = simplify_quick(G.det(method="berkowitz")) if n <= 4 else None
    G_inv = None
    if n <= CLOSED_FORM_INVERSE_MAX_N:
        adj = G.adjugate()
        G_inv = (adj / det).applyfunc(simplify_quick)
    return Transverse(n, beta, eps, sp.ImmutableMatrix(f), sp.ImmutableMatrix(df),
                      sp.ImmutableMatrix(G), det,
                      None if G_inv is None else sp.ImmutableMatrix(G_inv))


def z_map(x, f) -> sp.Matrix:
    """z = x . f^{-1}."""
    return group.product(x, group.inverse(f))


def M_z(z, f) -> sp.Matrix:
    """M_z = dr_{f^{-1}}(x) dl_z(f) = [[1, 0], [N zbar, e^{-f1 N}]] (docs/math.md, section 4)."""
    n = len(z)
    return group.dr(group.inverse(f), n) * group.dl(z, f)


def M_z_inverse(z, f) -> sp.Matrix:
    """Closed-form inverse of M_z: [[1, 0], [-e^{f1 N} N zbar, e^{f1 N}]]."""
    z = sp.Matrix(list(z))
    n = z.rows
    E = group.shift_exp(f[0], n - 1)
    col = -E * group.shift(n - 1) * z[1:, 0]
    out = sp.zeros(n, n)
    out[0, 0] = 1
    for i in range(n - 1):
        out[i + 1, 0] = col[i]
        for j in range(n - 1):
            out[i + 1, j + 1] = E[i, j]
    return out
