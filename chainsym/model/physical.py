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
    names = model.parameter_names
    q = [sym(s) for s in model.configuration]
    rng = np.random.default_rng(0)
    Q = rng.uniform(-1.5, 1.5, (len(q), PARAMETER_CHECK_SAMPLES))
    values = np.array([vals for _, vals, _ in parameter_sets], dtype=float).reshape(
        len(parameter_sets), len(names))
    shape = (len(parameter_sets), PARAMETER_CHECK_SAMPLES)
    env = {sym(p): values[:, i:i + 1] for i, p in enumerate(names)}
    env.update({s: Q[i][None, :] for i, s in enumerate(q)})
    try:
        with np.errstate(all="ignore"):
            M = [[_evaluate(model.mass_matrix[i, j], env, shape) for j in range(2)]
                 for i in range(2)]
            B = [[_evaluate(model.input_matrix[i, j], env, shape) for j in range(2)]
                 for i in range(2)]
    except (Unsupported, TypeError, ValueError, OverflowError):
        return                              # left to the symbolic checks of the derivation
    m11, m12, m21, m22 = M[0][0], M[0][1], M[1][0], M[1][1]
    b11, b12, b21, b22 = B[0][0], B[0][1], B[1][0], B[1][1]
    with np.errstate(all="ignore"):
        # scale-free tests (no products of entries, which could overflow for huge values)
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
        finite_b = np.isfinite(b11) & np.isfinite(b12) & np.isfinite(b21) & np.isfinite(b22)
        det_b = b11 * b22 - b12 * b21
        # |det B| / (|row 1| |row 2|): the sine of the angle between the rows
        r1, r2 = np.hypot(b11, b12), np.hypot(b21, b22)
        sine = (b11 / r1) * (b22 / r2) - (b12 / r1) * (b21 / r2)
        regular_b = np.abs(sine) > 1e-12
    m_syms = model.mass_matrix.free_symbols
    b_syms = model.input_matrix.free_symbols

    def shown(k: int, used) -> str:
        vals = [f"{p} = {values[k, i]:g}" for i, p in enumerate(names) if sym(p) in used]
        return f" ({', '.join(vals)})" if vals else ""

    def at(k: int, s: int) -> str:
        if not q or not any(sv in m_syms | b_syms for sv in q):
            return ""
        return " at " + ", ".join(f"{name} = {Q[i, s]:.3g}"
                                  for i, name in enumerate(model.configuration))

    hint_m = ("a mass matrix is symmetric positive definite: masses and inertias must be "
              "positive numbers")
    for k, (path, _, who) in enumerate(parameter_sets):
        if not finite_m[k].all():
            s = int(np.argmin(finite_m[k]))
            raise SpecError(path, f"the mass matrix is not finite with {who}"
                            f"{shown(k, m_syms)}{at(k, s)}", hint_m)
        if not symmetric[k].all():
            s = int(np.argmin(symmetric[k]))
            raise SpecError(path, f"the mass matrix is not symmetric with {who}{at(k, s)}: "
                            f"M12 = {m12[k, s]:.4g}, M21 = {m21[k, s]:.4g}", hint_m)
        if not definite[k].all():
            s = int(np.argmin(definite[k]))
            what = ("is singular" if near_singular[k, s] or det_m[k, s] == 0
                    else "is not positive definite")
            raise SpecError(path, f"the mass matrix {what} with {who}"
                            f"{shown(k, m_syms)}{at(k, s)}: M = [[{m11[k, s]:.4g}, "
                            f"{m12[k, s]:.4g}], [{m21[k, s]:.4g}, {m22[k, s]:.4g}]]", hint_m)
        if not finite_b[k].all():
            s = int(np.argmin(finite_b[k]))
            raise SpecError(path.replace("mass_matrix", "input_matrix"),
                            f"the input matrix is not finite with {who}{shown(k, b_syms)}"
                            f"{at(k, s)} (a division by zero?)",
                            "check the parameters the input matrix divides by (e.g. a wheel "
                            "radius must not be 0)")
        if not regular_b[k].any():
            raise SpecError(path.replace("mass_matrix", "input_matrix"),
                            f"the input matrix is singular with {who}{shown(k, b_syms)}: "
                            f"det B = {det_b[k, 0]:.4g}",
                            "the two inputs must act independently; check the parameters "
                            "in the input matrix")
