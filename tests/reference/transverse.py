"""The transverse function f(beta) of docs/math.md, section 3, its frame (z = x . f^{-1}, M_z,
chi) and the rate z'."""

from __future__ import annotations

import math

import numpy as np

from .group import (Mz_matrix, group_inverse, group_product, product_jvp, result_dtype,
                    right_jacobian_inv)


def transverse_factor(b, e, k, n):
    """F = exp(e (sin b X1 + cos b X_{k+2})) (0-based k, so k = 0 is F_1) and dF/db.

    The exp formula of section 2 with only c1 = a = e sin b and c_{k+2} = c = e cos b nonzero:
    F = (a, 0, .., 0, c, a c/2!, a^2 c/3!, ...), c at 0-based index k+1, i.e. for 0-based
    j >= k+1: F_j = a^{j-k-1} c/(j-k)!.  da/db = c, dc/db = -a.
    """
    a, c = e * np.sin(b), e * np.cos(b)
    F = np.zeros(np.shape(b) + (n,), dtype=result_dtype(b))
    dF = np.zeros_like(F)
    F[..., 0], dF[..., 0] = a, c
    for j in range(k + 1, n):
        p = j - k - 1                           # power of a
        F[..., j] = a ** p * c / math.factorial(p + 1)
        dterm = a ** p * (-a)
        if p > 0:
            dterm = dterm + p * a ** (p - 1) * c * c
        dF[..., j] = dterm / math.factorial(p + 1)
    return F, dF


def transverse(beta, eps):
    """f(beta) = F_{n-2}(b_{n-2}) . ... . F_1(b_1) and df/dbeta (analytic).

    beta, eps: (..., n-2). Returns f (..., n) and dfdb (..., n, n-2).
    F_k(b) = exp(eps_k (sin b X1 + cos b X_{k+1})).
    """
    beta = np.asarray(beta)
    eps = np.asarray(eps, dtype=float)
    if eps.shape != beta.shape:
        eps = np.broadcast_to(eps, beta.shape)
    r = beta.shape[-1]
    n = r + 2
    factors, tangents = [], []
    for k in range(r):                         # k = 0 <-> F_1
        F, dF = transverse_factor(beta[..., k], eps[..., k], k, n)
        factors.append(F)
        tangents.append(dF)
    if r == 1:
        return factors[0], tangents[0][..., None]
    zero = np.zeros_like(factors[0])
    # accumulate acc = F_{r} . F_{r-1} . ... with one tangent per beta component
    acc = factors[r - 1]
    dacc = [tangents[r - 1] if k == r - 1 else zero for k in range(r)]
    for idx in range(r - 2, -1, -1):
        nxt = factors[idx]
        dacc = [product_jvp(acc, dacc[k], nxt, tangents[idx] if k == idx else zero)
                for k in range(r)]
        acc = group_product(acc, nxt)
    return acc, np.stack(dacc, axis=-1)


def G_matrix(f, dfdb):
    """G = [g1(f), g2(f), df/dbeta_1, ..., df/dbeta_{n-2}]."""
    G = np.zeros(f.shape + (f.shape[-1],), dtype=result_dtype(f, dfdb))
    G[..., 0, 0] = 1.0
    G[..., 2:, 0] = f[..., 1:-1]               # g1(f) = (1, 0, f2, ..., f_{n-1})
    G[..., 1, 1] = 1.0                         # g2 = e2
    G[..., :, 2:] = dfdb
    return G


def z_of(x, f):
    """z = x . f^{-1}."""
    return group_product(x, group_inverse(f))


def frame(x, beta, eps):
    """Everything the laws need from (x, beta): f, df/dbeta, D = dr_{f^{-1}}, z, M_z, chi.

    One e^{-f1 N} serves D, M_z and f^{-1} = (-f1, -e^{-f1 N} fbar).
    """
    f, dfdb = transverse(beta, eps)
    D = right_jacobian_inv(f)
    f_inv = np.empty_like(f)
    f_inv[..., 0] = -f[..., 0]
    f_inv[..., 1:] = -np.einsum("...ij,...j->...i", D[..., 1:, 1:], f[..., 1:])
    z = group_product(x, f_inv)
    M = Mz_matrix(z, f, D)
    chi = M @ G_matrix(f, dfdb)
    return {"f": f, "dfdb": dfdb, "D": D, "z": z, "Mz": M, "chi": chi}


def z_rate(x_dot, beta_dot, z, f, dfdb, D=None, M=None):
    """Chain rule for z = x . f(beta)^{-1}: z' = dr_{f^{-1}} x' - M_z (df/dbeta) beta'.

    From x = z . f: dx = dr_f(z) dz + dl_z(f) df, dr_f^{-1} = dr_{f^{-1}}, M_z = dr_{f^{-1}} dl_z(f).
    """
    D = right_jacobian_inv(f) if D is None else D
    M = Mz_matrix(z, f, D) if M is None else M
    return (np.einsum("...ij,...j->...i", D, x_dot)
            - np.einsum("...ij,...jk,...k->...i", M, dfdb, beta_dot))
