"""simulate: fixed-step RK4 of the whole team and the leader, recorded every record_every
steps (the arrays the tests compare chainsym's trajectory.npz against)."""

from __future__ import annotations

import numpy as np

from .laws import KinematicLaw, dynamic_rhs, kinematic_rhs, resolve_gamma_delta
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
    """Fixed-step RK4 of the whole team and the leader; records every record_every steps."""
    sc = Scenario(spec)
    if law not in ("kinematic", "adaptive", "robust"):
        raise ValueError(f"unknown law {law!r}")
    if law != "kinematic" and sc.form != "A":
        raise ValueError("dynamic laws need a form A model")
    gamma, delta = resolve_gamma_delta(sc, t_final, dt, gamma, delta)
    klaw = KinematicLaw(sc, gamma, delta)
    steps = int(round(t_final / dt))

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
            _, diag = kinematic_rhs(sc, klaw, 0.0, state, diagnostics=True)
            state["u"] = u_from_v(diag["x"], diag["eta"])
        elif init != "rest":
            raise ValueError(f"unknown initial_velocity {init!r}")
        rate = lambda t, s: dynamic_rhs(sc, klaw, law, t, s, gains)[0]
    else:
        rate = lambda t, s: kinematic_rhs(sc, klaw, t, s)[0]

    rec = {k: [] for k in ("t", "x", "xd", "z", "beta")}
    if sc.form == "A":
        rec.update(q=[], qd=[])
    if dynamic:
        rec.update(u=[], tau=[], tau_cmd=[], a_hat=[])
    elif sc.form == "A":
        rec.update(u=[], u_cmd=[])

    def record(i, s):
        t = i * dt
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
            _, tau, diag = dynamic_rhs(sc, klaw, law, t, s, gains)
            rec["u"].append(s["u"].copy())
            rec["tau"].append(tau)
            rec["tau_cmd"].append(diag["tau_cmd"])
            rec["a_hat"].append(s["a_hat"].copy())
        elif sc.form == "A":
            _, diag = kinematic_rhs(sc, klaw, t, s, diagnostics=True)
            rec["u"].append(diag["u"])
            rec["u_cmd"].append(diag["u_cmd"])

    for i in range(steps + 1):
        if i % record_every == 0:
            record(i, state)
        if i < steps:
            state = rk4_step(rate, i * dt, state, dt)
    return {k: np.asarray(v) for k, v in rec.items()}
