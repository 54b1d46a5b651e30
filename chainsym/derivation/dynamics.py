"""Dynamics in chained velocities (MATH.md section 6, Properties 1-2).

M(q) u' + C(q, u) u + G(q) + D = B(q) tau with u = T v gives
    M~ = T^T M T,  C~ = T^T (M T' + C T),  G~ = T^T G,  B~ = T^T B.
T' = dT/dq dq uses the measured configuration velocity dq (slip included); chainsym keeps
these quantities in (q, u, dq) internally and rewrites them in chained coordinates for display
where the transform can be inverted. The regressor Y = d/da (M~ xi' + C~ xi + G~).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..errors import SpecError
from ..model.functions import BY_SYMPY
from ..model.spec import FormA, sym
from .chained import ChainedTransform, _fixed_params, brief
from .numeric import max_abs_at_random, simplify_matrix, simplify_quick


@dataclass(frozen=True)
class ChainedDynamics:
    dq: tuple[sp.Symbol, ...]              # measured q'
    xi: tuple[sp.Symbol, ...]
    dxi: tuple[sp.Symbol, ...]
    a: tuple[sp.Symbol, ...]               # inertia parameters
    M: sp.ImmutableMatrix
    B: sp.ImmutableMatrix
    C: sp.ImmutableMatrix
    Gvec: sp.ImmutableMatrix
    M_tilde: sp.ImmutableMatrix            # (q)
    C_tilde: sp.ImmutableMatrix            # (q, u, dq)
    G_tilde: sp.ImmutableMatrix            # (q)
    B_tilde: sp.ImmutableMatrix            # (q)
    Y: sp.ImmutableMatrix                  # (q, u, dq, xi, dxi)
    det_B_tilde: sp.Expr
    det_M_tilde: sp.Expr
    property1_residual: float              # max |N + N^T|, N = dM~/dt - 2 C~
    property2_residual: float              # max |M~ xi' + C~ xi + G~ - Y a|


def derive_dynamics(model: FormA, ct: ChainedTransform) -> ChainedDynamics:
    fixed = _fixed_params(model)
    dq = tuple(sym(f"d{s}") for s in model.configuration)
    xi = (sym("xi1"), sym("xi2"))
    dxi = (sym("dxi1"), sym("dxi2"))
    a = tuple(sym(p) for p in model.inertia_parameters)
    M = sp.Matrix(model.mass_matrix)
    B = sp.Matrix(model.input_matrix)
    C = sp.Matrix(model.coriolis_matrix)
    Gv = sp.Matrix(model.gravity)
    T = sp.Matrix(ct.T)
    dT = sum((T.diff(qi) * dqi for qi, dqi in zip(ct.q, dq)), sp.zeros(2, 2))
    Mt = simplify_matrix(T.T * M * T)
    Ct = simplify_matrix(T.T * (M * dT + C * T))
    Gt = simplify_matrix(T.T * Gv)
    Bt = simplify_matrix(T.T * B)

    detM = simplify_quick(M.det())
    if max_abs_at_random(1 / detM if detM != 0 else sp.oo, ct.q, fixed) == float("inf") or detM == 0:
        raise SpecError("model.dynamics.mass_matrix", f"the mass matrix is singular "
                        f"(det M = {brief(detM)})", "give a positive definite mass matrix")
    detB = simplify_quick(B.det())
    if detB == 0 or max_abs_at_random(1 / detB, ct.q, fixed) == float("inf"):
        raise SpecError("model.dynamics.input_matrix", f"the input matrix is singular "
                        f"(det B = {brief(detB)})", "the two inputs must act independently")

    # Property 2: linear in the inertia parameters; Y is the Jacobian
    lhs = Mt * sp.Matrix(dxi) + Ct * sp.Matrix(xi) + Gt
    Y = simplify_matrix(lhs.jacobian(a))
    no_a = {p: v for p, v in fixed.items() if p not in a}
    point = ct.q + ct.u + dq + xi + dxi + a
    p2 = max_abs_at_random(lhs - Y * sp.Matrix(a), point, no_a)
    if p2 > 1e-9:
        raise SpecError("model.inertia_parameters", "the dynamics are not linear in the inertia "
                        f"parameters {list(model.inertia_parameters)} (residual {p2:.3g})",
                        "list as inertia parameters the coefficients that enter M, C, G linearly")

    # Property 1 along the motion: dq = h(q, u, d)
    h_sub = dict(zip(dq, ct.h))
    dMt = sum((Mt.diff(qi) * dqi for qi, dqi in zip(ct.q, dq)), sp.zeros(2, 2))
    N = (dMt - 2 * Ct).subs(h_sub)
    p1 = max_abs_at_random(N + N.T, ct.q + ct.u + ct.d, fixed)
    return ChainedDynamics(dq, xi, dxi, a, sp.ImmutableMatrix(M), sp.ImmutableMatrix(B),
                           sp.ImmutableMatrix(C), sp.ImmutableMatrix(Gv), Mt, Ct, Gt, Bt, Y,
                           simplify_quick(Bt.det()), simplify_quick(Mt.det()),
                           p1, p2)


def velocity_to_chained(ct: ChainedTransform, dyn: ChainedDynamics) -> dict:
    """Substitutions that rewrite (q, u, dq) in chained coordinates (x, dx): q = c^{-1}(x),
    dq = J(q)^{-1} dx, u = T (dx1, dx2) -- None when the transform is not invertible."""
    if ct.inverse_map is None:
        return {}
    n = ct.n
    dx = sp.Matrix([sym(f"dx{i}") for i in range(1, n + 1)])
    Jx = sp.Matrix(ct.J).subs(dict(zip(ct.q, ct.inverse_map)))
    if Jx.rows != Jx.cols:
        return {}
    dq_x = simplify_matrix(Jx.inv() * dx)
    sub = dict(zip(ct.q, ct.inverse_map))
    sub.update(dict(zip(dyn.dq, dq_x)))
    return sub


# ---- the mass and input matrices at the given parameter values ----------------------------
#: Configurations at which M(q) and B(q) are evaluated (q drawn from [-1.5, 1.5], seed 0).
PARAMETER_CHECK_SAMPLES = 8

_NUMPY_FUNCS = {cls: f.numpy for cls, f in BY_SYMPY.items()}


class _Unsupported(Exception):
    pass


def _evaluate(expr: sp.Expr, env: dict, shape: tuple[int, ...]) -> np.ndarray:
    """``expr`` in floating point over arrays, walking the tree (no lambdify, no exec)."""
    if expr.is_Symbol:
        if expr not in env:
            raise _Unsupported(str(expr))
        return np.broadcast_to(env[expr], shape)
    if expr.is_Rational:
        return np.full(shape, expr.p / expr.q)
    if expr is sp.pi:
        return np.full(shape, np.pi)
    if expr is sp.E:
        return np.full(shape, np.e)
    if expr.is_Float:
        return np.full(shape, float(expr))
    args = [_evaluate(a, env, shape) for a in expr.args]
    if expr.is_Add:
        return np.sum(args, axis=0)
    if expr.is_Mul:
        return np.prod(args, axis=0)
    if expr.is_Pow:
        return np.power(args[0], args[1])
    func = _NUMPY_FUNCS.get(type(expr))
    if func is None:
        raise _Unsupported(type(expr).__name__)
    return func(*args)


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
    except (_Unsupported, TypeError, ValueError, OverflowError):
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
