"""Numerical transversality check: min |det G(beta)| over the torus of beta.

A dense grid over [0, 2 pi)^{n-2} finds the smallest |det G| and any sign change (det G is
continuous on the torus, so a sign change means a zero); the best grid points are then
refined locally. A spec whose f is not transverse for its eps is an input error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize as so
import sympy as sp

from .transverse import Transverse

GRID_BUDGET = 400_000


@dataclass(frozen=True)
class TransversalityResult:
    eps: tuple[float, ...]
    min_abs_det: float
    max_abs_det: float
    argmin: tuple[float, ...]
    sign_change: bool
    grid_points: int

    @property
    def transverse(self) -> bool:
        return (not self.sign_change and self.min_abs_det > 1e-14
                and self.min_abs_det > 1e-9 * self.max_abs_det)


def _det_function(tr: Transverse):
    args = list(tr.beta) + list(tr.eps)
    if tr.det_G is not None:
        f = sp.lambdify(args, tr.det_G, modules="numpy")
        return lambda B, E: np.broadcast_to(np.asarray(f(*B, *E), dtype=float), B[0].shape)
    nn = tr.n
    gf = sp.lambdify(args, list(tr.G), modules="numpy")

    def det(B, E):
        shape = B[0].shape
        flat = [np.ravel(b) for b in B]
        out = np.empty(flat[0].size)
        for s in range(0, flat[0].size, 20_000):
            sl = [b[s:s + 20_000] for b in flat]
            ones = np.ones_like(sl[0])
            entries = [np.asarray(g, dtype=float) * ones for g in gf(*sl, *E)]
            stacked = np.stack(entries, axis=-1).reshape(-1, nn, nn)
            out[s:s + 20_000] = np.linalg.det(stacked)
        return out.reshape(shape)
    return det


def check_transversality(tr: Transverse, eps: tuple[float, ...]) -> TransversalityResult:
    k = tr.n - 2
    det = _det_function(tr)
    per_dim = 721 if k == 1 else max(12, int(GRID_BUDGET ** (1.0 / k)))
    if k == 2:
        per_dim = 721
    axis = np.linspace(0.0, 2 * np.pi, per_dim, endpoint=False)
    grids = np.meshgrid(*([axis] * k), indexing="ij")
    vals = det(grids, eps)
    sign_change = bool(np.any(vals > 0) and np.any(vals < 0))
    absv = np.abs(vals)
    order = np.argsort(absv, axis=None)[:6]
    best = float(absv.flat[order[0]])
    arg = tuple(float(g.flat[order[0]]) for g in grids)
    if not sign_change:
        for idx in order:
            b0 = np.array([g.flat[idx] for g in grids])
            s = np.sign(vals.flat[idx]) or 1.0

            def obj(b, s=s):
                return float(s * det([np.array([bi]) for bi in b], eps)[0])

            res = so.minimize(obj, b0, method="Nelder-Mead",
                              options={"xatol": 1e-10, "fatol": 1e-16, "maxiter": 2000})
            val = abs(res.fun)
            if np.sign(res.fun) != 1.0:
                sign_change = True
            if val < best:
                best, arg = val, tuple(float(v) for v in np.mod(res.x, 2 * np.pi))
    return TransversalityResult(tuple(eps), best, float(absv.max()), arg, sign_change,
                                int(vals.size))
