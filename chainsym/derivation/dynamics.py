"""Dynamics in chained velocities (docs/math.md, section 6, Properties 1-2).

M(q) u' + C(q, u) u + G(q) + D = B(q) tau with u = T v gives
    M~ = T^T M T,  C~ = T^T (M T' + C T),  G~ = T^T G,  B~ = T^T B.
T' = dT/dq dq uses the measured configuration velocity dq (slip included); chainsym keeps
these quantities in (q, u, dq) internally and rewrites them in chained coordinates for display
where the transform can be inverted. The regressor Y = d/da (M~ xi' + C~ xi + G~).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp

from ..errors import SpecError
from ..model.spec import FormA
from ..model.symbols import (chained_rate_symbols, rate_symbols, sym, xi_rate_symbols,
                             xi_symbols)
from .chained import (ChainedTransform, _fixed_params, brief, identity_check, model_domain,
                      where)
from .numeric import REL_TOL, max_abs_at_random, simplify_matrix, simplify_quick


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
    property1_residual: float              # max |N + N^T| / (1 + sum |terms|), N = dM~/dt - 2 C~
    property2_residual: float              # max |M~ xi' + C~ xi + G~ - Y a| / (1 + ...)
    property1_figure: str = ""
    property2_figure: str = ""
    disturbance_sup: float | None = None   # sup over the domain of |d~| = |T^T d|

    @functools.cached_property
    def B_tilde_inv(self) -> sp.Matrix:
        """B~^{-1} (q): the dynamic laws' torque tau = B~^{-1} (...) (formed on first use)."""
        return simplify_matrix(sp.Matrix(self.B_tilde).inv())

    @functools.cached_property
    def M_inv(self) -> sp.Matrix:
        """M^{-1} (q): the plant's u' = M^{-1} (B tau - C u - G + d) (formed on first use)."""
        return simplify_matrix(sp.Matrix(self.M).inv())


def derive_dynamics(model: FormA, ct: ChainedTransform) -> ChainedDynamics:
    fixed = _fixed_params(model)
    dom = model_domain(model)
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
    if detM == 0 or max_abs_at_random(1 / detM, ct.q, fixed, domain=dom) == float("inf"):
        raise SpecError("model.dynamics.mass_matrix", f"the mass matrix is singular "
                        f"(det M = {brief(detM)})", "give a positive definite mass matrix")
    detB = simplify_quick(B.det())
    if detB == 0 or max_abs_at_random(1 / detB, ct.q, fixed, domain=dom) == float("inf"):
        raise SpecError("model.dynamics.input_matrix", f"the input matrix is singular "
                        f"(det B = {brief(detB)})", "the two inputs must act independently")

    # Property 2: linear in the inertia parameters; Y is the Jacobian
    lhs = Mt * sp.Matrix(dxi) + Ct * sp.Matrix(xi) + Gt
    Y = simplify_matrix(lhs.jacobian(a))
    no_a = {p: v for p, v in fixed.items() if p not in a}
    point = ct.q + ct.u + dq + xi + dxi + a
    p2, fig2, pt2 = identity_check(lhs - Y * sp.Matrix(a), point, no_a, dom)
    if p2 > REL_TOL:
        raise SpecError("model.inertia_parameters", "the dynamics are not linear in the inertia "
                        f"parameters {list(model.inertia_parameters)} ({fig2}"
                        + (f" at {where(pt2)})" if pt2 else ")"),
                        "list as inertia parameters the coefficients that enter M, C, G linearly")

    # Property 1 along the motion: dq = h(q, u, d)
    h_sub = dict(zip(dq, ct.h))
    dMt = sum((Mt.diff(qi) * dqi for qi, dqi in zip(ct.q, dq)), sp.zeros(2, 2))
    N = (dMt - 2 * Ct).subs(h_sub)
    p1, fig1, pt1 = identity_check(N + N.T, ct.q + ct.u + ct.d, fixed, dom)
    if pt1 and p1 > REL_TOL:
        fig1 += f" at {where(pt1)}"
    sup = disturbance_sup(model, ct, fixed, dom)
    return ChainedDynamics(dq, xi, dxi, a, sp.ImmutableMatrix(M), sp.ImmutableMatrix(B),
                           sp.ImmutableMatrix(C), sp.ImmutableMatrix(Gv), Mt, Ct, Gt, Bt, Y,
                           simplify_quick(Bt.det()), simplify_quick(Mt.det()),
                           p1, p2, fig1, fig2, sup)


def disturbance_sup(model: FormA, ct: ChainedTransform, fixed, dom) -> float | None:
    """max over random (q, u, t, disturbances) in the domain of the 2-norm of the
    chained-coordinate force d~ = T^T d (None without model.dynamics.disturbance_force);
    the disturbances are drawn within their bounds."""
    if model.disturbance_force is None:
        return None
    import numpy as np
    from ..model.symbols import T_SYM
    from .numeric import numpy_function
    T = sp.Matrix(ct.T)
    dt = T.T * sp.Matrix(model.disturbance_force)
    sub_d = {}
    for dd in model.disturbances:
        sub_d[sym(dd.name)] = sp.Symbol("_w_" + dd.name) * dd.bound
    e = (dt[0] ** 2 + dt[1] ** 2).subs(sub_d)
    free = sorted(e.free_symbols - set(fixed), key=str)
    fn = numpy_function(free + list(fixed), e)
    rng = np.random.default_rng(1)
    box = {s: dom.get(s, (-1.5, 1.5)) for s in free}
    for s in free:
        if s == T_SYM:
            box[s] = (0.0, 10.0)
        elif s.name.startswith("_w_"):
            box[s] = (-1.0, 1.0)
    K = 512
    vals = [rng.uniform(*box[s], K) for s in free] + [np.float64(v) for v in fixed.values()]
    with np.errstate(all="ignore"):
        out = np.asarray(fn(*vals), dtype=float) * np.ones(K)
    if not np.all(np.isfinite(out)):
        return float("inf")
    return float(np.sqrt(np.max(out)))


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
