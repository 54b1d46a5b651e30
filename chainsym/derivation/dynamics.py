"""Dynamics in chained velocities (docs/math.md, section 6, Properties 1-2).

M(q) u' + C(q, u) u + G(q) + D = B(q) tau with u = T v gives
    M~ = T^T M T,  C~ = T^T (M T' + C T),  G~ = T^T G,  B~ = T^T B.
T' = dT/dq dq uses the measured configuration velocity dq (slip included); chainsym keeps
these quantities in (q, u, dq) internally and rewrites them in chained coordinates for display
where the transform can be inverted. The regressor Y = d/da (M~ xi' + C~ xi + G~).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..errors import SpecError
from ..model.spec import FormA
from ..model.symbols import (chained_rate_symbols, rate_symbols, sym, xi_rate_symbols,
                             xi_symbols)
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
    dq = rate_symbols(model.configuration)
    xi = xi_symbols()
    dxi = xi_rate_symbols()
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
    dx = sp.Matrix(chained_rate_symbols(n))
    Jx = sp.Matrix(ct.J).subs(dict(zip(ct.q, ct.inverse_map)))
    if Jx.rows != Jx.cols:
        return {}
    dq_x = simplify_matrix(Jx.inv() * dx)
    sub = dict(zip(ct.q, ct.inverse_map))
    sub.update(dict(zip(dyn.dq, dq_x)))
    return sub
