"""The Lie group of docs/math.md, section 2 (any n >= 3), vectorised over leading axes."""

from __future__ import annotations

import math

import numpy as np


def result_dtype(*arrays):
    """Common float/complex dtype of the arguments (complex when any is complex)."""
    return np.result_type(*arrays, 1.0)


def group_product(x, y):
    """x.y: (x1 + y1, e^{y1 N} xbar + ybar); (x.y)_i = x_i + y_i + sum_k y1^k/k! x_{i-k}."""
    x, y = np.asarray(x), np.asarray(y)
    out = (x + y).astype(result_dtype(x, y), copy=True)
    n = x.shape[-1]
    y1 = y[..., 0]
    for p in range(2, n):                      # p = i - 1 (0-based), i >= 3
        for k in range(1, p):                  # k = 1 .. i-2
            out[..., p] = out[..., p] + y1 ** k / math.factorial(k) * x[..., p - k]
    return out


def product_jvp(x, dx, y, dy):
    """Directional derivative of x.y along (dx, dy) (the product is polynomial)."""
    x, dx, y, dy = map(np.asarray, (x, dx, y, dy))
    out = (dx + dy).astype(result_dtype(x, dx, y, dy), copy=True)
    n = x.shape[-1]
    y1, dy1 = y[..., 0], dy[..., 0]
    for p in range(2, n):
        for k in range(1, p):
            out[..., p] = out[..., p] + (
                y1 ** (k - 1) / math.factorial(k - 1) * dy1 * x[..., p - k]
                + y1 ** k / math.factorial(k) * dx[..., p - k])
    return out


def shift_exp_matrix(s, dim):
    """e^{sN} for the dim x dim lower shift N: entries s^{i-j}/(i-j)! for i >= j."""
    s = np.asarray(s)
    E = np.zeros(s.shape + (dim, dim), dtype=result_dtype(s))
    for i in range(dim):
        for j in range(i + 1):
            E[..., i, j] = s ** (i - j) / math.factorial(i - j)
    return E


def shift_exp_apply(s, w):
    """e^{sN} w for w of shape (..., dim)."""
    return np.einsum("...ij,...j->...i", shift_exp_matrix(s, w.shape[-1]), w)


def group_inverse(x):
    """x^{-1} = (-x1, -e^{-x1 N} xbar)."""
    x = np.asarray(x)
    out = np.empty_like(x, dtype=result_dtype(x))
    out[..., 0] = -x[..., 0]
    out[..., 1:] = -shift_exp_apply(-x[..., 0], x[..., 1:])
    return out


def group_exp(c):
    """exp(c1 X1 + sum_{j>=2} cj Xj): x1 = c1, xj = sum_{k=2}^{j} c1^{j-k} ck/(j-k+1)!."""
    c = np.asarray(c)
    out = np.zeros_like(c, dtype=result_dtype(c))
    n = c.shape[-1]
    out[..., 0] = c[..., 0]
    for p in range(1, n):                      # p = j - 1
        for q in range(1, p + 1):              # q = k - 1
            out[..., p] = out[..., p] + c[..., 0] ** (p - q) * c[..., q] / math.factorial(p - q + 1)
    return out


def group_exp_jvp(c, dc):
    """Directional derivative of group_exp at c along dc."""
    c, dc = np.asarray(c), np.asarray(dc)
    out = np.zeros_like(c, dtype=result_dtype(c, dc))
    n = c.shape[-1]
    out[..., 0] = dc[..., 0]
    for p in range(1, n):
        for q in range(1, p + 1):
            r = p - q
            term = c[..., 0] ** r * dc[..., q]
            if r > 0:
                term = term + r * c[..., 0] ** (r - 1) * dc[..., 0] * c[..., q]
            out[..., p] = out[..., p] + term / math.factorial(r + 1)
    return out


def dilation(s, x):
    """d_s(x) = (s x1, s x2, s^2 x3, ..., s^{n-1} xn)."""
    x = np.asarray(x)
    powers = np.array([1] + list(range(1, x.shape[-1])), dtype=float)
    return x * s ** powers


def g1_field(x):
    """g1(x) = (1, 0, x2, ..., x_{n-1})."""
    x = np.asarray(x)
    out = np.zeros_like(x, dtype=result_dtype(x))
    out[..., 0] = 1.0
    out[..., 2:] = x[..., 1:-1]
    return out


def g2_field(x):
    out = np.zeros_like(np.asarray(x), dtype=result_dtype(x))
    out[..., 1] = 1.0
    return out


def right_jacobian_inv(f):
    """dr_{f^{-1}}(x) = blockdiag(1, e^{-f1 N}) (independent of x)."""
    f = np.asarray(f)
    n = f.shape[-1]
    D = np.zeros(f.shape[:-1] + (n, n), dtype=result_dtype(f))
    D[..., 0, 0] = 1.0
    D[..., 1:, 1:] = shift_exp_matrix(-f[..., 0], n - 1)
    return D


def Mz_matrix(z, f, D=None):
    """M_z = [[1, 0], [N zbar, e^{-f1 N}]]  (D = dr_{f^{-1}} may be passed in)."""
    if D is None:
        D = right_jacobian_inv(f)
    M = D.astype(result_dtype(z, D), copy=True)
    M[..., 2:, 0] = z[..., 1:-1]             # N zbar = (0, z2, ..., z_{n-1}) below the 1
    return M
