"""The CasADi functions chainsym emits, all per agent so that code size does not grow with
the team or the graph. The graph coupling enters the runtime as data (neighbour sums).

Stage functions (the hot loop calls these; every one takes (s, e, ed, t, c, g)):
  pre   -> z                      transformed state z = x . f(beta)^{-1}
  mid   -> s' (kinematic) | z'    after the first exchange (e)
  post  -> s'                     dynamic laws, after the second exchange (e')
  out   -> recorded outputs       [x, z, eta, (u_cmd, tau, v)]
  gam   -> gamma                  the bound on |phi~| in Delta (the run's summary reads it)
and leader(sd, t, g) -> (sd', x_d, x_d'). What a spec's optional fields add is emitted only
when the spec uses them: pre outputs z - c (formation offsets, consts "offset"), the plant
receives clip(tau_cmd) and the kinematic law's robot clip(T eta) (model.input_limits /
velocity_limits, bounds in the globals), and sat(s/phi) replaces sign(s) in the dynamic laws
(controller.boundary_layer, phi in the globals). Named building blocks (transverse, law_core,
eta_dot and, for a form-A model with dynamics, matrices: M~, C~, G~, B~ and Y) are emitted
too, for inspection and tests; closed_loop_<tag> (Emitted.checks) is serialised beside the
artifact for the runtime's stiffness checks, never compiled.

Every quantity comes from the derivation (the inverses B~^-1, M^-1, M_z^-1 and the gamma
map included); this module only translates them into CasADi.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import sympy as sp

from ..model.symbols import T_SYM, chained_symbols, sym
from ..derivation.derive import Derivation
from ..model.vocabulary import LAW_TAGS, LAWS_BY_FORM
from . import abi
from .layout import Layout, make_layout
from .translate import matrix_to_casadi, to_casadi


@dataclass(frozen=True)
class Emitted:
    functions: dict[str, ca.Function]     # name (without prefix) -> Function
    layouts: dict[str, Layout]            # law -> layout
    stage_names: dict[str, dict[str, str]]  # law -> {pre, mid, post, out} -> function name
    #: law -> closed_loop_<tag>: one agent's closed loop with its neighbours held (the
    #: runtime's stiffness checks; serialised beside the artifact, never compiled)
    checks: dict[str, ca.Function] = field(default_factory=dict)


def _trig_expanded(m) -> sp.Matrix:
    """sin 2b -> 2 sin b cos b etc.: CasADi shares sin b, cos b but not sin 2b (fewer libm
    calls in the hot loop)."""
    return sp.Matrix(m).applyfunc(sp.expand_trig)


def _vec(sx: ca.SX) -> ca.SX:
    return ca.reshape(sx, sx.numel(), 1)


class _Builder:
    def __init__(self, d: Derivation):
        self.d = d
        self.spec = d.spec
        self.n = d.n
        self.tr = d.transverse
        self.form_a = self.spec.is_form_a

    # ---- the kinematic law core -------------------------------------------------------
    def law_core(self) -> ca.Function:
        """(x, beta, e, t, gamma_t, eps, delta, decay, floor) -> (eta, beta', z, chi, Lambda).
        [eta, -beta'] = -chi^{-1} (e + Delta), chi^{-1} = G^{-1} M_z^{-1} (docs/math.md, sections 4-5)."""
        n, tr = self.n, self.tr
        x, beta, e = ca.SX.sym("x", n), ca.SX.sym("beta", n - 2), ca.SX.sym("e", n)
        t, gam, eps = ca.SX.sym("t"), ca.SX.sym("gamma", n), ca.SX.sym("eps", n - 2)
        delta, decay, floor = ca.SX.sym("delta", n), ca.SX.sym("decay"), ca.SX.sym("floor")
        env = {s: x[i] for i, s in enumerate(chained_symbols(n))}
        env.update({s: beta[i] for i, s in enumerate(tr.beta)})
        env.update({s: eps[i] for i, s in enumerate(tr.eps)})
        memo: dict = {}
        z = ca.vertcat(*[to_casadi(c, env, memo) for c in _trig_expanded(self.d.z)])
        chi = matrix_to_casadi(_trig_expanded(self.d.chi), env)
        zs = chained_symbols(n, "z")
        envz = dict(env)
        envz.update({s: z[i] for i, s in enumerate(zs)})
        mz_inv = matrix_to_casadi(_trig_expanded(self.d.M_z_inv), envz)
        smooth = ca.exp(-decay * t) + floor
        Delta = (gam + delta) * e / ca.sqrt(e * e + smooth)
        w = -(e + Delta)
        r = ca.mtimes(mz_inv, w)
        if tr.G_inv is not None:
            sol = ca.mtimes(matrix_to_casadi(_trig_expanded(tr.G_inv), env), r)
        else:
            sol = _solve_G(matrix_to_casadi(_trig_expanded(tr.G), env), r)
        eta, betadot = sol[0:2], -sol[2:]
        Lam = ca.mtimes(chi[:, 0:2].T, e)
        return ca.Function("law_core", [x, beta, e, t, gam, eps, delta, decay, floor],
                           [eta, betadot, z, _vec(chi), Lam],
                           ["x", "beta", "e", "t", "gamma", "eps", "delta", "decay", "floor"],
                           ["eta", "beta_dot", "z", "chi", "Lambda"])

    def transverse(self) -> ca.Function:
        n, tr = self.n, self.tr
        x, beta, eps = ca.SX.sym("x", n), ca.SX.sym("beta", n - 2), ca.SX.sym("eps", n - 2)
        env = {s: x[i] for i, s in enumerate(chained_symbols(n))}
        env.update({s: beta[i] for i, s in enumerate(tr.beta)})
        env.update({s: eps[i] for i, s in enumerate(tr.eps)})
        memo: dict = {}
        f = ca.vertcat(*[to_casadi(c, env, memo) for c in tr.f])
        z = ca.vertcat(*[to_casadi(c, env, memo) for c in self.d.z])
        G = matrix_to_casadi(sp.Matrix(tr.G), env)
        return ca.Function("transverse", [x, beta, eps], [f, z, _vec(G)], ["x", "beta", "eps"],
                           ["f", "z", "G"])

    def eta_dot(self, core: ca.Function) -> ca.Function:
        """eta' = d eta/dx x' + d eta/dbeta beta' + d eta/de e' + d eta/dt (forward-mode AD);
        gamma_t is held fixed here (the stage functions differentiate through it too)."""
        n = self.n
        x, beta, e, t = ca.SX.sym("x", n), ca.SX.sym("beta", n - 2), ca.SX.sym("e", n), ca.SX.sym("t")
        dx, dbeta, de = ca.SX.sym("dx", n), ca.SX.sym("dbeta", n - 2), ca.SX.sym("de", n)
        gam, eps, delta = ca.SX.sym("gamma", n), ca.SX.sym("eps", n - 2), ca.SX.sym("delta", n)
        decay, floor = ca.SX.sym("decay"), ca.SX.sym("floor")
        eta = core(x, beta, e, t, gam, eps, delta, decay, floor)[0]
        etad = ca.jtimes(eta, ca.vertcat(x, beta, e, t), ca.vertcat(dx, dbeta, de, 1))
        return ca.Function("eta_dot", [x, beta, e, t, dx, dbeta, de, gam, eps, delta, decay, floor],
                           [etad], ["x", "beta", "e", "t", "dx", "dbeta", "de", "gamma", "eps",
                                    "delta", "decay", "floor"], ["eta_dot"])


def _solve_G(G: ca.SX, r: ca.SX) -> ca.SX:
    """G^{-1} r for G = [g1(f), g2, df/dbeta] (n >= 4): g1(f) = (1, 0, f2, ..)
    and g2 = e2 give y1 = r1 - D_1 y_b, y2 = r2 - D_2 y_b; the rows 3..n leave the
    (n - 2) x (n - 2) system (D_i - f_i D_1) y_b = r_i - f_i r1, solved by Cramer's rule
    for n = 4 (docs/math.md, section 3)."""
    n = G.shape[0]
    # the structure the elimination rests on: g1(f) = (1, 0, ...), g2 = e2; any other G is
    # solved as a whole
    e2 = [1.0 if i == 1 else 0.0 for i in range(n)]
    if not (_is_const(G[0, 0], 1.0) and _is_const(G[1, 0], 0.0)
            and all(_is_const(G[i, 1], e2[i]) for i in range(n))):
        return ca.solve(G, r)
    D = G[:, 2:]
    g = G[2:, 0]
    A = D[2:, :] - ca.mtimes(g, D[0, :])
    b = r[2:] - g * r[0]
    if n == 4:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        yb = ca.vertcat(b[0] * A[1, 1] - A[0, 1] * b[1], A[0, 0] * b[1] - A[1, 0] * b[0]) / det
    else:
        yb = ca.solve(A, b)
    y1 = r[0] - ca.mtimes(D[0, :], yb)
    y2 = r[1] - ca.mtimes(D[1, :], yb)
    return ca.vertcat(y1, y2, yb)


def _is_const(e: ca.SX, value: float) -> bool:
    """Whether the SX scalar ``e`` is the constant ``value``."""
    return bool(e.is_constant()) and float(ca.evalf(e)) == value


def _gamma_expr(b: _Builder, env: dict, f1: ca.SX, memo: dict) -> ca.SX:
    """The bound on |phi~| used in Delta: explicit controller.gamma (in x, t) or the derived
    |blockdiag(1, e^{-f1 N})| gamma_raw (docs/math.md, section 4)."""
    n = b.n
    ctl = b.spec.controller
    if ctl.gamma is not None:
        return ca.vertcat(*[to_casadi(gm, env, memo) for gm in ctl.gamma])
    raw = ca.vertcat(*[to_casadi(gm, env, memo) for gm in b.d.gamma_raw])
    E = ca.SX.zeros(n, n)
    for (i, j), entry in b.d.gamma_map(f1).items():
        E[i, j] = entry
    return ca.mtimes(ca.fabs(E), raw)


def emit(d: Derivation) -> Emitted:
    b = _Builder(d)
    spec = d.spec
    core = b.law_core()
    fns: dict[str, ca.Function] = {"law_core": core, "transverse": b.transverse(),
                                   "eta_dot": b.eta_dot(core)}
    laws = LAWS_BY_FORM[spec.form]
    if not getattr(spec.model, "dynamics_given", True):
        laws = ("kinematic",)             # no model.dynamics: the kinematic law only
    layouts, stages, checks = {}, {}, {}
    for law in laws:
        L = make_layout(spec, law)
        layouts[law] = L
        names = _stage_functions(b, L, core, fns, checks)
        stages[law] = names
    fns["leader"] = _leader(b, layouts[laws[0]])
    if b.form_a and d.dynamics is not None:
        fns.update(_dynamics_blocks(b, layouts["adaptive"]))
    return Emitted(fns, layouts, stages, checks)


def _agent_env(b: _Builder, s: ca.SX, c: ca.SX, t: ca.SX):
    """Map every SymPy symbol of the spec to its slot in (s, c, t)."""
    spec = b.spec
    env: dict = {T_SYM: t}
    memo: dict = {}
    model = spec.model
    for k, (pname, _) in enumerate(model.parameters):
        env[sym(pname)] = c[k]
    xs = chained_symbols(b.n)
    if b.form_a:
        ct = b.d.chained
        for k, qs in enumerate(ct.q):
            env[qs] = s[k]
        for k, dd in enumerate(model.disturbances):
            env[ct.d[k]] = to_casadi(dd.expr, env, memo)
        x = ca.vertcat(*[to_casadi(e, env, memo) for e in ct.state_map])
    else:
        x = s[0:b.n]
    for k, xsym in enumerate(xs):
        env[xsym] = x[k]
    return env, memo, x


def _pack(L: Layout, part: str, **values: ca.SX) -> ca.SX:
    """The vector ``part`` of layout L from its named entries (an entry not given is 0)."""
    unknown = set(values) - {k for k, _ in L.entries(part)}
    if unknown:
        raise KeyError(f"{sorted(unknown)} are not entries of the {part} of {L.law}")
    return ca.vertcat(*[values[k] if k in values else ca.SX.zeros(size)
                        for k, size in L.entries(part) if size])


@dataclass
class _Agent:
    """One agent's symbolic inputs (s, e, ed, t, c, g) and the kinematic law's terms in them,
    shared by the stage functions of one law."""

    inp: dict[str, ca.SX]
    env: dict                  # every SymPy symbol of the spec -> its slot
    x: ca.SX
    gam: ca.SX
    eta: ca.SX
    betadot: ca.SX
    z: ca.SX
    Lam: ca.SX


def _agent_law(b: _Builder, L: Layout, core: ca.Function) -> tuple[_Agent, dict]:
    """The stage inputs, the chained state, gamma and the law core's terms; with the memo
    of the translations the form-B phi shares."""
    n = b.n
    size = {"s": L.ns, "e": n, "ed": n, "t": 1, "c": L.nc, "g": L.ng}
    inp = {k: ca.SX.sym(k, size[k]) for k in abi.STAGE_INPUTS}
    s, e, t, c, g = (inp[k] for k in ("s", "e", "t", "c", "g"))
    env, memo, x = _agent_env(b, s, c, t)
    beta = s[L.slot("state", "beta")]
    eps = c[L.slot("consts", "eps")]
    decay, floor = g[L.slot("globals", "decay")], g[L.slot("globals", "floor")]
    delta = g[L.slot("globals", "delta")]
    # f1 for the gamma transform
    envb = dict(env)
    envb.update({bs: beta[i] for i, bs in enumerate(b.tr.beta)})
    envb.update({es: eps[i] for i, es in enumerate(b.tr.eps)})
    f1 = to_casadi(sp.expand_trig(b.tr.f[0]), envb, {})
    gam = _gamma_expr(b, env, f1, memo)
    eta, betadot, z, chi_v, Lam = core(x, beta, e, t, gam, eps, delta, decay, floor)
    return _Agent(inp, env, x, gam, eta, betadot, z, Lam), memo


def _stage_functions(b: _Builder, L: Layout, core: ca.Function, fns: dict,
                     checks: dict | None = None) -> dict[str, str]:
    """The stage functions of law ``L.law`` into ``fns`` (and its closed loop into
    ``checks``); returns {pre, mid, (post,) out, gam} -> function name."""
    a, memo = _agent_law(b, L, core)
    zdot, envh = None, None
    if b.form_a:
        sdot, outv, zdot, envh = _robot(b, L, a)
    else:
        sdot, outv = _chained(b, L, a, memo)
    tag = LAW_TAGS[L.law]
    args, argn = [a.inp[k] for k in abi.STAGE_INPUTS], list(abi.STAGE_INPUTS)
    c = a.inp["c"]
    if zdot is not None:
        fns[f"mid_{tag}"] = ca.Function(f"mid_{tag}", args, [zdot], argn, ["zdot"])
    # the exchanged quantity: z - c_j with a formation offset c_j (docs/math.md, section 10)
    z_ex = a.z - c[L.slot("consts", "offset")] if L.offsets else a.z
    fns[f"pre_{tag}"] = ca.Function(f"pre_{tag}", args, [z_ex], argn, ["z"])
    if L.dynamic:
        fns[f"post_{tag}"] = ca.Function(f"post_{tag}", args, [sdot], argn, ["sdot"])
        names = {"pre": f"pre_{tag}", "mid": f"mid_{tag}", "post": f"post_{tag}"}
    else:
        fns[f"mid_{tag}"] = ca.Function(f"mid_{tag}", args, [sdot], argn, ["sdot"])
        names = {"pre": f"pre_{tag}", "mid": f"mid_{tag}"}
    fns[f"out_{tag}"] = ca.Function(f"out_{tag}", args, [outv], argn, ["out"])
    fns[f"gam_{tag}"] = ca.Function(f"gam_{tag}", args, [a.gam], argn, ["gamma"])
    if checks is not None:
        M_t = (matrix_to_casadi(sp.Matrix(b.d.dynamics.M_tilde), envh) if zdot is not None
               else ca.SX.zeros(2, 2))
        checks[L.law] = _closed_loop(tag, L, a.inp, z_ex, sdot, zdot, M_t)
    names["out"] = f"out_{tag}"
    names["gam"] = f"gam_{tag}"
    return names


def _chained(b: _Builder, L: Layout, a: _Agent, memo: dict) -> tuple[ca.SX, ca.SX]:
    """Form B: (s', outputs) of x' = g1 v1 + g2 v2 + phi with v = eta."""
    n, x, eta = b.n, a.x, a.eta
    phi = ca.vertcat(*[to_casadi(p_, a.env, memo) for p_ in b.d.phi])
    xdot = ca.vertcat(eta[0], eta[1], *[eta[0] * x[i - 1] for i in range(2, n)]) + phi
    sdot = _pack(L, "state", q=xdot, beta=a.betadot)
    outv = _pack(L, "out", x=x, z=a.z, eta=eta)
    return sdot, outv


def _robot(b: _Builder, L: Layout, a: _Agent):
    """Form A: (s', outputs, z' (dynamic laws; else None), the environment with u) of the
    robot q' = h(q, u, d) under the kinematic law (u = T eta, clipped by
    model.velocity_limits) or under a dynamic law (u in the state)."""
    ct, env, s, g = b.d.chained, a.env, a.inp["s"], a.inp["g"]
    envh = dict(env)
    if L.dynamic:
        u = s[L.slot("state", "u")]
    else:
        T = matrix_to_casadi(sp.Matrix(ct.T), env)
        # the commanded velocities, saturated by model.velocity_limits before the robot
        u = _clip(ca.mtimes(T, a.eta), b.spec.model.velocity_limits, g, L, "u_lim")
    for k, us in enumerate(ct.u):
        envh[us] = u[k]
    qdot = ca.vertcat(*[to_casadi(e_, envh, {}) for e_ in ct.h])
    T = matrix_to_casadi(sp.Matrix(ct.T), env)
    u_cmd = ca.mtimes(T, a.eta)
    if not L.dynamic:
        sdot = _pack(L, "state", q=qdot, beta=a.betadot)
        outv = _pack(L, "out", x=a.x, z=a.z, eta=a.eta, u_cmd=u_cmd, v=a.eta, u=u)  # tau: none
        return sdot, outv, None, envh
    sdot, outv, zdot = _dynamic_law(b, L, a, envh, u, qdot, u_cmd)
    return sdot, outv, zdot, envh


def _dynamic_law(b: _Builder, L: Layout, a: _Agent, envh: dict, u: ca.SX, qdot: ca.SX,
                 u_cmd: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """(s', outputs, z') of the adaptive or robust law: tau = B~^{-1} (...) driving the
    plant M u' + C u + G = B tau + d (docs/math.md, sections 6-8)."""
    dyn, spec = b.d.dynamics, b.spec
    s, e, ed, t, c, g = (a.inp[k] for k in ("s", "e", "ed", "t", "c", "g"))
    eta = a.eta
    S = matrix_to_casadi(sp.Matrix(b.d.chained.S), envh)
    v = ca.mtimes(S, u)
    sdir = _pack(L, "state", q=qdot, beta=a.betadot)     # u' and a_hat' held at 0
    zdot = ca.jtimes(a.z, s, sdir)
    etadot = ca.jtimes(eta, ca.vertcat(s, e, t), ca.vertcat(sdir, ed, 1))
    envy = dict(envh)
    envy.update({dqs: qdot[k] for k, dqs in enumerate(dyn.dq)})
    envy.update({dyn.xi[0]: eta[0], dyn.xi[1]: eta[1],
                 dyn.dxi[0]: etadot[0], dyn.dxi[1]: etadot[1]})
    Y = matrix_to_casadi(sp.Matrix(dyn.Y), envy)
    Bt_inv = matrix_to_casadi(dyn.B_tilde_inv, envh)
    rho = to_casadi(spec.model.disturbance_bound, envh, {})
    rhs, ahat_dot = _torque_terms(L, s, c, g, Y, v - eta, rho, a.Lam)
    tau_cmd = ca.mtimes(Bt_inv, rhs)
    # what the actuators deliver: saturated by model.input_limits (the law unchanged)
    tau = _clip(tau_cmd, spec.model.input_limits, g, L, "tau_lim")
    udot = _plant(b, envh, u, tau)
    sdot = _pack(L, "state", q=qdot, u=udot, beta=a.betadot, a_hat=ahat_dot)
    outv = _pack(L, "out", x=a.x, z=a.z, eta=eta, u_cmd=u_cmd, tau=tau, v=v,
                 tau_cmd=tau_cmd)
    return sdot, outv, zdot


def _torque_terms(L: Layout, s: ca.SX, c: ca.SX, g: ca.SX, Y: ca.SX, vt: ca.SX, rho: ca.SX,
                  Lam: ca.SX) -> tuple[ca.SX, ca.SX]:
    """(B~ tau, a_hat') of the adaptive law (Theorem 2) or the robust law (Theorem 3), with
    sign(s) or, under controller.boundary_layer, sat(s / phi)."""
    K = c[L.slot("consts", "K")]
    if L.phi:      # controller.boundary_layer: sat(s / phi), continuous
        phi_bl = g[L.slot("globals", "phi")]

        def sgn(w):
            return ca.fmin(ca.fmax(w / phi_bl, -1), 1)
    else:
        sgn = ca.sign
    if L.law == "adaptive":
        a_hat = s[L.slot("state", "a_hat")]
        Gam = c[L.slot("consts", "Gamma")]
        rhs = -K * vt + ca.mtimes(Y, a_hat) - rho * sgn(vt) - Lam
        ahat_dot = -Gam * ca.mtimes(Y.T, vt)
    else:
        a_bar = c[L.slot("consts", "a_bar")]
        gamma_a = c[L.slot("consts", "gamma_a")]
        rhs = (-K * vt + ca.mtimes(Y, a_bar)
               - gamma_a * ca.mtimes(Y, sgn(ca.mtimes(Y.T, vt)))
               - rho * sgn(vt) - Lam)
        ahat_dot = ca.SX.zeros(0)
    return rhs, ahat_dot


def _plant(b: _Builder, envh: dict, u: ca.SX, tau: ca.SX) -> ca.SX:
    """u' of the plant M(q) u' + C(q, u) u + G(q) = B(q) tau + d with the agent's own
    parameters (d = model.dynamics.disturbance_force, absent: 0)."""
    dyn, model = b.d.dynamics, b.spec.model
    Minv = matrix_to_casadi(dyn.M_inv, envh)
    Bm = matrix_to_casadi(sp.Matrix(dyn.B), envh)
    Cm = matrix_to_casadi(sp.Matrix(dyn.C), envh)
    Gm = matrix_to_casadi(sp.Matrix(dyn.Gvec), envh)
    force = ca.mtimes(Bm, tau) - ca.mtimes(Cm, u) - Gm
    if model.disturbance_force is not None:
        # + d(q, u, t, disturbances): the constraint's own force (the laws see rho)
        force = force + matrix_to_casadi(sp.Matrix(model.disturbance_force), envh)
    return ca.mtimes(Minv, force)


def _closed_loop(tag: str, L: Layout, inp: dict, z_ex: ca.SX, sdot: ca.SX,
                 zdot: ca.SX | None, M_t: ca.SX) -> ca.Function:
    """closed_loop_<tag>(s, r, rd, t, c, g, w) -> (J, sdot, M~): one agent's closed-loop
    right-hand side with its neighbours held and its exact Jacobian J = d sdot / ds.

    With the neighbours (and the leader) frozen, e = w (z - c) - r and e' = w z' - rd,
    where w = sum_i a_ji + b_j, r = sum_i a_ji (z_i - c_i) + b_j x_d and rd = sum_i a_ji z_i'
    + b_j x_d' (docs/math.md, section 5): the plant, the law, beta' and a_hat' of one agent
    as one function of its own state. M~ (dynamic laws; else 0) is for the modes' names."""
    s, e, ed = inp["s"], inp["e"], inp["ed"]
    n = e.numel()
    r, rd, w = ca.SX.sym("r", n), ca.SX.sym("rd", n), ca.SX.sym("w")
    e_cl = w * z_ex - r
    if zdot is not None:
        ed_cl = w * ca.substitute(zdot, e, e_cl) - rd
        f_cl = ca.substitute([sdot], [e, ed], [e_cl, ed_cl])[0]
    else:
        f_cl = ca.substitute(sdot, e, e_cl)
    M_cl = ca.substitute(_vec(M_t), e, e_cl)
    J = ca.jacobian(f_cl, s)
    ins = [s, r, rd, inp["t"], inp["c"], inp["g"], w]
    return ca.Function(f"closed_loop_{tag}", ins, [J, f_cl, M_cl],
                       ["s", "r", "rd", "t", "c", "g", "w"], ["J", "sdot", "M_tilde"])


def _clip(w: ca.SX, limits, g: ca.SX, L: Layout, entry: str) -> ca.SX:
    """w with the limited components clipped to [lo, hi] read from the globals ``entry``
    (lo, hi of each limited component in order); without limits w itself, so that a spec
    without them emits no clip at all (and no infinity ever reaches the C code)."""
    if not limits:
        return w
    lim = g[L.slot("globals", entry)]
    parts = [w[i] for i in range(w.numel())]
    for k, (i, _, _) in enumerate(limits):
        parts[i] = ca.fmin(ca.fmax(w[i], lim[2 * k]), lim[2 * k + 1])
    return ca.vertcat(*parts)


def _leader(b: _Builder, L: Layout) -> ca.Function:
    """(sd, t, g) -> (sd', x_d, x_d'): form A integrates q_d' = h(q_d, u_d(t), 0) with the
    model's default parameters; form B x_d' = g1(x_d) v1d + g2 v2d."""
    spec, n = b.spec, b.n
    sd, t, g = ca.SX.sym("sd", L.nd), ca.SX.sym("t"), ca.SX.sym("g", L.ng)
    env: dict = {T_SYM: t}
    memo: dict = {}
    model = spec.model
    for pname, val in model.parameters:
        env[sym(pname)] = ca.SX(float(val))
    vel = [to_casadi(v, env, memo) for v in spec.leader.velocities]
    if b.form_a:
        ct = b.d.chained
        env.update({qs: sd[k] for k, qs in enumerate(ct.q)})
        env.update({us: vel[k] for k, us in enumerate(ct.u)})
        env.update({ds: ca.SX(0.0) for ds in ct.d})
        qdot = ca.vertcat(*[to_casadi(e_, env, memo) for e_ in ct.h])
        xd = ca.vertcat(*[to_casadi(e_, env, memo) for e_ in ct.state_map])
        J = matrix_to_casadi(sp.Matrix(ct.J), env)
        xdd = ca.mtimes(J, qdot)
        sdd = qdot
    else:
        xd = sd
        xdd = ca.vertcat(vel[0], vel[1], *[vel[0] * sd[i - 1] for i in range(2, n)])
        sdd = xdd
    return ca.Function("leader", [sd, t, g], [sdd, xd, xdd], ["sd", "t", "g"],
                       ["sd_dot", "xd", "xd_dot"])


def _dynamics_blocks(b: _Builder, L: Layout) -> dict[str, ca.Function]:
    """M~, C~, G~, B~ and Y as functions of (q, u, dq, xi, dxi, c), for inspection and tests."""
    d = b.d
    ct, dyn = d.chained, d.dynamics
    nq = len(ct.q)
    q, u, dq = ca.SX.sym("q", nq), ca.SX.sym("u", 2), ca.SX.sym("dq", nq)
    xi, dxi, c = ca.SX.sym("xi", 2), ca.SX.sym("dxi", 2), ca.SX.sym("c", L.n_params)
    env: dict = {}
    for k, (pname, _) in enumerate(b.spec.model.parameters):
        env[sym(pname)] = c[k]
    env.update({qs: q[k] for k, qs in enumerate(ct.q)})
    env.update({us: u[k] for k, us in enumerate(ct.u)})
    env.update({s_: dq[k] for k, s_ in enumerate(dyn.dq)})
    env.update({dyn.xi[0]: xi[0], dyn.xi[1]: xi[1], dyn.dxi[0]: dxi[0], dyn.dxi[1]: dxi[1]})
    xs = chained_symbols(b.n)
    env.update({xs[k]: to_casadi(e_, env, {}) for k, e_ in enumerate(ct.state_map)})
    mats = [matrix_to_casadi(sp.Matrix(getattr(dyn, k)), env)
            for k in ("M_tilde", "C_tilde", "G_tilde", "B_tilde", "Y")]
    return {"matrices": ca.Function("matrices", [q, u, dq, xi, dxi, c], [_vec(m) for m in mats],
                                    ["q", "u", "dq", "xi", "dxi", "c"],
                                    ["M_tilde", "C_tilde", "G_tilde", "B_tilde", "Y"])}
