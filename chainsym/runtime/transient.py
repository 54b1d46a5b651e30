"""What the transient will cost, per agent at t = 0: the demand and the Lyapunov parts.

The demand is |tau| (the dynamic laws' commanded torques), |u| (the commanded velocities
T eta) and |beta'|; the parts of the theorems' Lyapunov function (docs/math.md, sections 5
and 7) are the kinematic part V_z = 1/2 (z_j - c_j - x_d)^T e_j (1/2 z~^T H z~ summed over
the agents), the velocity error V_v = 1/2 v~^T M~ v~ and, for the adaptive law, the
parameter error V_a = 1/2 (a_hat - a)^T Gamma^-1 (a_hat - a) with the agent's true a.

A warning is given when the demand exceeds a declared limit (model.input_limits,
model.velocity_limits) ten-fold, and when V_a is more than half of V: a parameter error
that large drives a large v~ transient (and the adaptation mode with it).
"""

from __future__ import annotations

import numpy as np

#: demand beyond this many times a declared limit is reported
DEMAND_FACTOR = 10.0
#: V_a above this share of V at t = 0 is reported
VA_SHARE = 0.5


def transient(run, watch) -> tuple[dict | None, list[str]]:
    """(summary.json's ``transient``: per agent name the figures at t = 0, the warnings)."""
    spec, L = run.spec, run.L
    ev = watch.last if watch is not None else None
    if ev is None or spec.m == 0:
        return None, []
    idx = ev["idx"]
    names = spec.agents.names
    out, S, C = run.out[idx], run.S[idx], run.C[idx]
    form_a = L.is_form_a
    beta_dot = ev["sdot"][:, L.slot("state", "beta")]
    e = ev["Z"] * ev["w"][:, None] - ev["r"]
    Vz = 0.5 * np.sum((ev["Z"] - ev["xd"][None, :]) * e, axis=1)
    rows: dict[str, dict] = {}
    fig = {"beta_dot": np.linalg.norm(beta_dot, axis=1), "V_z": Vz}
    if form_a:
        fig["u"] = np.linalg.norm(out[:, L.slot("out", "u_cmd")], axis=1)
    if L.dynamic:
        tau_key = "tau_cmd" if L.n_tau_lim else "tau"
        fig["tau"] = np.linalg.norm(out[:, L.slot("out", tau_key)], axis=1)
        vt = out[:, L.slot("out", "v")] - out[:, L.slot("out", "eta")]
        fig["V_v"] = 0.5 * np.einsum("ji,jik,jk->j", vt, ev["M"], vt)
    if L.law == "adaptive":
        model = spec.model
        pnames = [p for p, _ in model.parameters]
        ai = [pnames.index(p) for p in model.inertia_parameters]
        a_true = C[:, L.slot("consts", "params")][:, ai]
        a_hat = S[:, L.slot("state", "a_hat")]
        gam = C[:, L.slot("consts", "Gamma")]
        fig["V_a"] = 0.5 * np.sum((a_hat - a_true) ** 2 / gam, axis=1)
    parts = [k for k in ("V_z", "V_v", "V_a") if k in fig]
    V = sum(fig[k] for k in parts)
    notes = []
    for a, j in enumerate(idx):
        rows[names[j]] = {k: float(v[a]) for k, v in fig.items()}
        rows[names[j]]["V"] = float(V[a])
    if "V_a" in fig:
        with np.errstate(all="ignore"):
            share = np.where(V > 0, fig["V_a"] / V, 0.0)
        a = int(np.argmax(share))
        if share[a] > VA_SHARE:
            notes.append(f"agent {names[idx[a]]}'s parameter error dominates the Lyapunov "
                         f"function at t = 0 (V_a = {fig['V_a'][a]:.3g} of V = {V[a]:.3g}, "
                         f"V_z = {fig['V_z'][a]:.3g}, V_v = {fig['V_v'][a]:.3g}): expect a "
                         "large velocity-error transient; start a_hat0 nearer the robot's "
                         "parameters")
    for key, limits, what, field in (("tau", getattr(spec.model, "input_limits", None),
                                      "|tau|", "model.input_limits"),
                                     ("u", getattr(spec.model, "velocity_limits", None),
                                      "|u|", "model.velocity_limits")):
        if key not in fig or not limits:
            continue
        bound = max(max(abs(lo), abs(hi)) for _, lo, hi in limits)
        a = int(np.argmax(fig[key]))
        if fig[key][a] > DEMAND_FACTOR * bound:
            notes.append(f"agent {names[idx[a]]} demands {what} = {fig[key][a]:.3g} at t = 0, "
                         f"over {DEMAND_FACTOR:g} times its limit {bound:g} ({field}): the "
                         "law's guarantees assume inputs it cannot have; start the agents "
                         "nearer the leader or use a larger eps")
    return rows, notes
