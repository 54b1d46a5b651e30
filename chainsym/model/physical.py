"""The physical checks of a form A model at its parameter values, run by the loader.

M(q) must be symmetric positive definite and B(q) finite and regular at the model's default
parameters and at every agent's, at a few configurations: a zero or negative mass or a zero
wheel radius is a spec error before anything is derived. Expressions are evaluated by a tree
walk over NumPy arrays (no code is generated, no lambdify).
"""

from __future__ import annotations

import numpy as np
import sympy as sp

from ..errors import SpecError
from .evaluate import Unsupported, tree_function
from .spec import FormA
from .symbols import sym

#: Configurations at which M(q) and B(q) are evaluated (q drawn from [-1.5, 1.5], seed 0).
PARAMETER_CHECK_SAMPLES = 8

def _evaluate(expr: sp.Expr, env: dict, shape: tuple[int, ...]) -> np.ndarray:
    """``expr`` in floating point over arrays of the given shape (a tree walk)."""
    args = list(env)
    return np.broadcast_to(tree_function(args, expr)(*(env[a] for a in args)), shape)


def check_mass_and_input(model: FormA, parameter_sets: list[tuple[str, tuple[float, ...], str]]
                         ) -> None:
    """M(q) must be symmetric positive definite and B(q) finite and not singular, at every
    given parameter set (the model's values and every agent's), at a few configurations.

    ``parameter_sets`` holds (YAML path, values in model order, who) triples, checked in
    order; the first failure is a ``SpecError`` on its path. Expressions are evaluated by a
    tree walk over NumPy arrays (no code is generated), so the loader can call this.
    """
    if not parameter_sets:
        return
    where = _Where(model, parameter_sets)
    try:
        with np.errstate(all="ignore"):
            M = where.entries(model.mass_matrix)
            B = where.entries(model.input_matrix)
    except (Unsupported, TypeError, ValueError, OverflowError):
        return                              # left to the symbolic checks of the derivation
    mass, inputs = _mass_tests(*M), _input_tests(*B)
    for k, (path, _, who) in enumerate(parameter_sets):
        _check_mass(path, who, k, M, mass, where)
        _check_input(path.replace("mass_matrix", "input_matrix"), who, k, inputs, where)


class _Where:
    """The sample (parameter sets x configurations) and how a failure names its place."""

    def __init__(self, model: FormA, parameter_sets) -> None:
        self.model = model
        self.names = names = model.parameter_names
        self.q = q = [sym(s) for s in model.configuration]
        rng = np.random.default_rng(0)
        self.Q = Q = rng.uniform(-1.5, 1.5, (len(q), PARAMETER_CHECK_SAMPLES))
        self.values = values = np.array([vals for _, vals, _ in parameter_sets],
                                        dtype=float).reshape(len(parameter_sets), len(names))
        self.shape = (len(parameter_sets), PARAMETER_CHECK_SAMPLES)
        self.env = {sym(p): values[:, i:i + 1] for i, p in enumerate(names)}
        self.env.update({s: Q[i][None, :] for i, s in enumerate(q)})
        self.m_syms = model.mass_matrix.free_symbols
        self.b_syms = model.input_matrix.free_symbols

    def entries(self, matrix) -> tuple[np.ndarray, ...]:
        """The 2x2 ``matrix`` over the sample: (11, 12, 21, 22)."""
        return tuple(_evaluate(matrix[i, j], self.env, self.shape)
                     for i in range(2) for j in range(2))

    def shown(self, k: int, used) -> str:
        vals = [f"{p} = {self.values[k, i]:g}" for i, p in enumerate(self.names)
                if sym(p) in used]
        return f" ({', '.join(vals)})" if vals else ""

    def at(self, k: int, s: int) -> str:
        if not self.q or not any(sv in self.m_syms | self.b_syms for sv in self.q):
            return ""
        return " at " + ", ".join(f"{name} = {self.Q[i, s]:.3g}"
                                  for i, name in enumerate(self.model.configuration))


def _mass_tests(m11, m12, m21, m22) -> dict[str, np.ndarray]:
    """Scale-free tests of M over the sample (no products of entries, which could overflow
    for huge values): finite, symmetric, positive definite, and det M."""
    with np.errstate(all="ignore"):
        scale_m = np.maximum(np.maximum(np.abs(m11), np.abs(m12)),
                             np.maximum(np.abs(m21), np.abs(m22)))
        finite_m = np.isfinite(m11) & np.isfinite(m12) & np.isfinite(m21) & np.isfinite(m22)
        symmetric = np.abs(m12 - m21) <= 1e-9 * scale_m
        det_m = m11 * m22 - m12 * m21
        # M = D C D with D = diag(sqrt(m11), sqrt(m22)): positive definite iff m11, m22 > 0
        # and the correlation c = m12 / sqrt(m11 m22) has |c| < 1
        corr = m12 / (np.sqrt(np.abs(m11)) * np.sqrt(np.abs(m22)))
        near_singular = (m11 > 0) & (m22 > 0) & (np.abs(1.0 - corr * corr) <= 1e-12)
        definite = (m11 > 0) & (m22 > 0) & (1.0 - corr * corr > 1e-12)
    return {"finite": finite_m, "symmetric": symmetric, "det": det_m,
            "near_singular": near_singular, "definite": definite}


def _input_tests(b11, b12, b21, b22) -> dict[str, np.ndarray]:
    """Tests of B over the sample: finite, regular (the sine of the angle between its rows,
    |det B| / (|row 1| |row 2|), away from 0), and det B."""
    with np.errstate(all="ignore"):
        finite_b = np.isfinite(b11) & np.isfinite(b12) & np.isfinite(b21) & np.isfinite(b22)
        det_b = b11 * b22 - b12 * b21
        r1, r2 = np.hypot(b11, b12), np.hypot(b21, b22)
        sine = (b11 / r1) * (b22 / r2) - (b12 / r1) * (b21 / r2)
        regular_b = np.abs(sine) > 1e-12
    return {"finite": finite_b, "det": det_b, "regular": regular_b}


_HINT_M = ("a mass matrix is symmetric positive definite: masses and inertias must be "
           "positive numbers")


def _check_mass(path: str, who: str, k: int, M, t: dict, where: _Where) -> None:
    """SpecError on ``path`` for the first test M fails at parameter set k."""
    m11, m12, m21, m22 = M
    if not t["finite"][k].all():
        s = int(np.argmin(t["finite"][k]))
        raise SpecError(path, f"the mass matrix is not finite with {who}"
                        f"{where.shown(k, where.m_syms)}{where.at(k, s)}", _HINT_M)
    if not t["symmetric"][k].all():
        s = int(np.argmin(t["symmetric"][k]))
        raise SpecError(path, f"the mass matrix is not symmetric with {who}{where.at(k, s)}: "
                        f"M12 = {m12[k, s]:.4g}, M21 = {m21[k, s]:.4g}", _HINT_M)
    if not t["definite"][k].all():
        s = int(np.argmin(t["definite"][k]))
        what = ("is singular" if t["near_singular"][k, s] or t["det"][k, s] == 0
                else "is not positive definite")
        raise SpecError(path, f"the mass matrix {what} with {who}"
                        f"{where.shown(k, where.m_syms)}{where.at(k, s)}: M = "
                        f"[[{m11[k, s]:.4g}, {m12[k, s]:.4g}], [{m21[k, s]:.4g}, "
                        f"{m22[k, s]:.4g}]]", _HINT_M)


def _check_input(path: str, who: str, k: int, t: dict, where: _Where) -> None:
    """SpecError on ``path`` for the first test B fails at parameter set k."""
    if not t["finite"][k].all():
        s = int(np.argmin(t["finite"][k]))
        raise SpecError(path, f"the input matrix is not finite with {who}"
                        f"{where.shown(k, where.b_syms)}{where.at(k, s)} (a division by "
                        "zero?)", "check the parameters the input matrix divides by (e.g. "
                        "a wheel radius must not be 0)")
    if not t["regular"][k].any():
        raise SpecError(path, f"the input matrix is singular with {who}"
                        f"{where.shown(k, where.b_syms)}: det B = {t['det'][k, 0]:.4g}",
                        "the two inputs must act independently; check the parameters "
                        "in the input matrix")
