"""The Lie group of the n-dimensional chained system (docs/math.md, section 2).

Coordinates x = (x1, xbar), xbar = (x2..xn); N is the (n-1)x(n-1) lower shift matrix and
(e^{sN})_{ij} = s^{i-j}/(i-j)!. The product x.y = (x1 + y1, e^{y1 N} xbar + ybar) makes the
chained vector fields g1 = (1, 0, x2, .., x_{n-1}) and g2 = e2 left-invariant.
"""

from __future__ import annotations

from typing import Sequence

import sympy as sp


def shift_exp(s: sp.Expr, size: int) -> sp.Matrix:
    """e^{sN} for the size x size lower shift matrix N."""
    return sp.Matrix(size, size, lambda i, j: s ** (i - j) / sp.factorial(i - j) if i >= j else 0)


def shift(size: int) -> sp.Matrix:
    """The lower shift matrix N."""
    return sp.Matrix(size, size, lambda i, j: 1 if i == j + 1 else 0)


def _col(v: Sequence[sp.Expr]) -> sp.Matrix:
    return sp.Matrix(list(v))


def g1(x: Sequence[sp.Expr]) -> sp.Matrix:
    """g1(x) = (1, 0, x2, ..., x_{n-1})."""
    x = list(x)
    return sp.Matrix([1, 0] + x[1:-1])


def g2(n: int) -> sp.Matrix:
    return sp.Matrix([0, 1] + [0] * (n - 2))


def product(x: Sequence[sp.Expr], y: Sequence[sp.Expr]) -> sp.Matrix:
    """x . y = (x1 + y1, e^{y1 N} xbar + ybar)."""
    x, y = _col(x), _col(y)
    n = x.rows
    bar = shift_exp(y[0], n - 1) * x[1:, 0] + y[1:, 0]
    return sp.Matrix([x[0] + y[0]] + list(bar))


def inverse(x: Sequence[sp.Expr]) -> sp.Matrix:
    """x^{-1} = (-x1, -e^{-x1 N} xbar)."""
    x = _col(x)
    n = x.rows
    bar = -shift_exp(-x[0], n - 1) * x[1:, 0]
    return sp.Matrix([-x[0]] + list(bar))


def identity(n: int) -> sp.Matrix:
    return sp.zeros(n, 1)


def dl(x: Sequence[sp.Expr], y: Sequence[sp.Expr]) -> sp.Matrix:
    """dl_x(y) = d(x.y)/dy: the identity except column 1 = (1, 0, N e^{y1 N} xbar)."""
    x, y = _col(x), _col(y)
    n = x.rows
    out = sp.eye(n)
    col = shift(n - 1) * shift_exp(y[0], n - 1) * x[1:, 0]
    for i in range(n - 1):
        out[i + 1, 0] = col[i]
    return out


def dr(y: Sequence[sp.Expr], n: int | None = None) -> sp.Matrix:
    """dr_y(x) = d(x.y)/dx = blockdiag(1, e^{y1 N}); it does not depend on x."""
    y = _col(y)
    n = y.rows if n is None else n
    return sp.diag(1, shift_exp(y[0], n - 1))


def exp(c: Sequence[sp.Expr]) -> sp.Matrix:
    """exp(c1 X1 + sum_{j>=2} cj Xj) with X1 = g1, Xj = d/dxj:
    x1 = c1, xj = sum_{k=2}^{j} c1^{j-k} ck / (j-k+1)!."""
    c = list(c)
    n = len(c)
    x = [c[0]]
    for j in range(2, n + 1):
        x.append(sum(c[0] ** (j - k) * c[k - 1] / sp.factorial(j - k + 1) for k in range(2, j + 1)))
    return sp.Matrix(x)


def dilation(s: sp.Expr, x: Sequence[sp.Expr]) -> sp.Matrix:
    """d_s(x) = (s x1, s x2, s^2 x3, ..., s^{n-1} xn): a group automorphism."""
    x = list(x)
    return sp.Matrix([s * x[0]] + [s ** (i) * x[i] for i in range(1, len(x))])
