"""simulate: fixed-step RK4 of the whole team and the leader, recorded every record_every
steps (the arrays the tests compare chainsym's trajectory.npz against)."""

from __future__ import annotations

import numpy as np

from .laws import IdealExchange, KinematicLaw, dynamic_rhs, kinematic_rhs, resolve_gamma_delta
from .network import NetworkExchange
from .plant import chained_of_q, u_from_v
from .scenario import Scenario, rk4_step
from .transverse import transverse, z_of


def _agent_vector(sc: Scenario, spec: dict, key: str, default):
    vals = []
    for a in spec["team"]["agents"]:
        vals.append(a.get(key, default))
    return np.array(vals, dtype=float)


def simulate(spec: dict, law: str, t_final: float, dt: float, record_every: int = 1,
             gamma=None, delta=None) -> dict[str, np.ndarray]:
    """Fixed-step RK4 of the whole team and the leader; records every record_every steps.
    With a network block (docs/math.md, section 13) the agents hear through
    network.NetworkExchange, and the result also holds ``messages`` and ``messages_lost``
    (counts over the steps simulated, 0-d arrays)."""
    sc = Scenario(spec)
    if law not in ("kinematic", "adaptive", "robust"):
        raise ValueError(f"unknown law {law!r}")
    if law != "kinematic" and sc.form != "A":
        raise ValueError("dynamic laws need a form A model")
    gamma, delta = resolve_gamma_delta(sc, t_final, dt, gamma, delta)
    klaw = KinematicLaw(sc, gamma, delta)
    steps = int(round(t_final / dt))
    net = (NetworkExchange(spec, sc.names, sc.offset, dt, steps)
           if spec.get("network") is not None else IdealExchange(sc))

    state = {"beta": sc.beta0.copy(), "L": sc.leader_state0.copy()}
    if sc.form == "A":
        state["q"] = sc.q0.copy()
    else:
        state["x"] = sc.x0.copy()

    dynamic = law != "kinematic"
    if dynamic:
        ctrl = sc.ctrl
        defaults = [float(spec["model"]["parameters"][k]) for k in sc.inertia]
        a_bar_c = ctrl.get("a_bar", defaults)
        a_hat_c = ctrl.get("a_hat0", a_bar_c)
        gains = {"K": np.asarray(ctrl["K"], dtype=float),
                 "Gamma": np.asarray(ctrl.get("Gamma", [0.0, 0.0]), dtype=float),
                 "gamma_a": float(ctrl.get("gamma_a", 0.0)),
                 "a_bar": _agent_vector(sc, spec, "a_bar", a_bar_c)}
        if law == "adaptive":
            state["a_hat"] = _agent_vector(sc, spec, "a_hat0", a_hat_c)
        else:
            state["a_hat"] = gains["a_bar"].copy()    # robust: the constant a_bar is recorded
        state["u"] = np.zeros((sc.m, 2))
        init = (spec.get("simulation") or {}).get("initial_velocity", "rest")
        if init == "matched":
            net.at(0, 0)                    # what stage 0 of step 0 hears
            _, diag = kinematic_rhs(sc, klaw, 0.0, state, diagnostics=True, exchange=net)
            state["u"] = u_from_v(diag["x"], diag["eta"])
        elif init != "rest":
            raise ValueError(f"unknown initial_velocity {init!r}")
        rate = lambda t, s: dynamic_rhs(sc, klaw, law, t, s, gains, net)[0]
    else:
        rate = lambda t, s: kinematic_rhs(sc, klaw, t, s, exchange=net)[0]

    rec = {k: [] for k in ("t", "x", "xd", "z", "beta")}
    if sc.form == "A":
        rec.update(q=[], qd=[])
    if dynamic:
        rec.update(u=[], tau=[], tau_cmd=[], a_hat=[])
    else:
        rec.update(eta=[])
        if sc.form == "A":
            rec.update(u=[], u_cmd=[])

    def record(i, s):
        t = i * dt
        net.at(i, 0)                        # the outputs at t_i: what stage 0 of step i hears
        x = chained_of_q(s["q"]) if sc.form == "A" else s["x"]
        f, _ = transverse(s["beta"], sc.eps)
        rec["t"].append(t)
        rec["x"].append(x.copy())
        rec["xd"].append(sc.leader_chained(s["L"]).copy())
        rec["z"].append(z_of(x, f))
        rec["beta"].append(s["beta"].copy())
        if sc.form == "A":
            rec["q"].append(s["q"].copy())
            rec["qd"].append(s["L"].copy())
        if dynamic:
            _, tau, diag = dynamic_rhs(sc, klaw, law, t, s, gains, net)
            rec["u"].append(s["u"].copy())
            rec["tau"].append(tau)
            rec["tau_cmd"].append(diag["tau_cmd"])
            rec["a_hat"].append(s["a_hat"].copy())
        else:
            _, diag = kinematic_rhs(sc, klaw, t, s, diagnostics=True, exchange=net)
            rec["eta"].append(diag["eta"])
            if sc.form == "A":
                rec["u"].append(diag["u"])
                rec["u_cmd"].append(diag["u_cmd"])

    def staged(i):
        """rate for step i, telling the exchange which RK4 stage (0..3, rk4_step's order of
        calls) each call is."""
        stages = iter(range(4))

        def r(t, s):
            net.at(i, next(stages))
            return rate(t, s)
        return r

    for i in range(steps + 1):
        if i % record_every == 0:
            record(i, state)
        if i < steps:
            state = rk4_step(staged(i), i * dt, state, dt)
    out = {k: np.asarray(v) for k, v in rec.items()}
    if isinstance(net, NetworkExchange):
        out["messages"] = np.asarray(net.messages)
        out["messages_lost"] = np.asarray(net.lost_count)
    return out
