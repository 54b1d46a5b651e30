"""The CasADi functions of one robot's exported controller, composed from the stage
functions chainsym emits (codegen.functions.emit) and nothing else, so that the exported
numbers are the Controller's (runtime/controller.py): the same control period.

  <id>_z     (t, q, u, w, c, g)                       -> z      the message to send
  <id>_zd    (t, q, u, w, e, c, g)                    -> z'     dynamic laws: the second one
  <id>_core  (t, q, u, w, z, e, zd, ed, D, c, g)      -> (input, w_next, x, gamma, eta)

w = [beta, a_hat] holds the law's own states; ``input`` is what the robot applies over the
period (torques for the dynamic laws after model.input_limits, velocities after
model.velocity_limits for the kinematic law of form A, chained inputs for form B); w_next
is w one RK4 step later with the measurements and the messages held (the agent's own z, z'
follow the stage beta: e + D (z_stage - z)).
"""

from __future__ import annotations

from dataclasses import dataclass

RK4 = ((0.0, 1.0), (0.5, 2.0), (0.5, 2.0), (1.0, 1.0))


@dataclass(frozen=True)
class AgentFunctions:
    z: object            # casadi.Function
    zd: object | None    # casadi.Function (dynamic laws) or None
    core: object         # casadi.Function
    input_entry: str     # the output entry the robot applies: tau, u, u_cmd or eta


def input_entry(L) -> str:
    if L.dynamic:
        return "tau"
    if L.is_form_a:
        return "u" if L.n_u_lim else "u_cmd"
    return "eta"


def agent_functions(fns: dict, stages: dict, L, dt: float, ident: str) -> AgentFunctions:
    """The three functions of the module docstring from the emitted ``fns`` of layout L."""
    import casadi as ca
    n, nq, nb = L.n, L.nq, L.n - 2
    nw = nb + (L.p if L.law == "adaptive" else 0)
    t, q, u = ca.SX.sym("t"), ca.SX.sym("q", nq), ca.SX.sym("u", 2)
    w = ca.SX.sym("w", nw)
    c, g = ca.SX.sym("c", L.nc), ca.SX.sym("g", L.ng)
    z, e = ca.SX.sym("z", n), ca.SX.sym("e", n)
    zd, ed = ca.SX.sym("zd", n), ca.SX.sym("ed", n)
    D = ca.SX.sym("D")
    pre, out, gam = fns[stages["pre"]], fns[stages["out"]], fns[stages["gam"]]
    mid = fns[stages["mid"]]
    rate_fn = fns[stages["post"]] if L.dynamic else mid
    zero = ca.SX.zeros(n)

    def state(wv):
        return ca.vertcat(q, u, wv) if L.dynamic else ca.vertcat(q, wv)

    def rates(s, es, eds, ts):
        sd = rate_fn(s, es, eds, ts, c, g)
        return ca.vertcat(sd[L.slot("state", "beta")], sd[L.slot("state", "a_hat")])

    s0 = state(w)
    z_fn = ca.Function(f"{ident}_z", [t, q, u, w, c, g], [pre(s0, zero, zero, t, c, g)],
                       ["t", "q", "u", "w", "c", "g"], ["z"])
    zd_fn = (ca.Function(f"{ident}_zd", [t, q, u, w, e, c, g], [mid(s0, e, zero, t, c, g)],
                         ["t", "q", "u", "w", "e", "c", "g"], ["zd"])
             if L.dynamic else None)
    edv = ed if L.dynamic else zero
    o = out(s0, e, edv, t, c, g)
    acc, k_prev = ca.SX.zeros(nw), None
    for off, wt in RK4:
        ts = t + off * dt
        if k_prev is None:
            k_prev = rates(s0, e, edv, ts)
        else:
            ws = w + off * dt * k_prev
            s = state(ws)
            es = e + D * (pre(s, zero, zero, ts, c, g) - z)
            eds = ed + D * (mid(s, es, zero, ts, c, g) - zd) if L.dynamic else zero
            k_prev = rates(s, es, eds, ts)
        acc = acc + wt * k_prev
    w_next = w + dt / 6.0 * acc
    entry = input_entry(L)
    outs = [o[L.slot("out", entry)], w_next, o[L.slot("out", "x")],
            gam(s0, e, edv, t, c, g), o[L.slot("out", "eta")]]
    core = ca.Function(f"{ident}_core", [t, q, u, w, z, e, zd, ed, D, c, g],
                       [ca.cse(v) for v in outs],
                       ["t", "q", "u", "w", "z", "e", "zd", "ed", "D", "c", "g"],
                       ["input", "w_next", "x", "gamma", "eta"])
    return AgentFunctions(z_fn, zd_fn, core, entry)
