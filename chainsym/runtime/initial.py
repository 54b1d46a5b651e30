"""The arrays a run starts from: the agents' initial states S (m x ns), their constants C
(m x nc) and the globals g, in the law's layout (codegen/layout.py), built from the team's
arrays without a loop over agents; and the initial headings the run wraps into (-pi, pi].
"""

from __future__ import annotations

import math

import numpy as np

from ..codegen.layout import Layout
from ..model.spec import Spec


def heading_wraps(spec: Spec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(agents, given, equivalent) arrays of the agents whose initial heading (model.heading)
    lies outside (-pi, pi]: the run starts them at the equivalent angle, the same pose, so
    that the law does not unwind whole turns."""
    model = spec.model
    k = getattr(model, "heading", None)
    if k is None or not spec.m:
        return np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0)
    th = spec.agents.init[:, k]
    j = np.flatnonzero(~((-math.pi < th) & (th <= math.pi)))
    th = th[j]
    return j, th, th - 2 * math.pi * np.ceil((th - math.pi) / (2 * math.pi))

def heading_notes(spec: Spec) -> list[str]:
    idx, given, equiv = heading_wraps(spec)
    if not idx.size:
        return []
    name = spec.model.configuration[spec.model.heading]
    shown = ", ".join(f"{spec.agents.names[int(j)]} {name} = {th:.6g} -> {eq:.6g}"
                      for j, th, eq in zip(idx[:5], given[:5].tolist(), equiv[:5].tolist()))
    more = f" and {idx.size - 5} more" if idx.size > 5 else ""
    return [f"heading: {idx.size} agent(s) start outside (-pi, pi]: {shown}{more}; they "
            f"start at the equivalent angle (the same pose) so that the law does not unwind "
            f"whole turns"]

def initial_state(spec: Spec, L: Layout) -> np.ndarray:
    team = spec.agents
    S = np.zeros((spec.m, L.ns))
    S[:, L.slot("state", "q")] = team.init
    idx, _, eq = heading_wraps(spec)
    if idx.size:
        S[idx, spec.model.heading] = eq
    S[:, L.slot("state", "beta")] = team.beta0
    if L.law == "adaptive":
        S[:, L.slot("state", "a_hat")] = team.a_hat0
    return S

def constants(spec: Spec, L: Layout) -> np.ndarray:
    team = spec.agents
    C = np.zeros((spec.m, L.nc))
    ctl = spec.controller
    slot = {name: L.slot("consts", name) for name, _ in L.entries("consts")}
    C[:, slot["params"]] = team.parameters
    C[:, slot["eps"]] = team.eps
    C[:, slot["K"]] = ctl.K[:2] if ctl.K else 0.0
    if L.p:
        C[:, slot["Gamma"]] = ctl.Gamma
        C[:, slot["a_bar"]] = team.a_bar
    C[:, slot["gamma_a"]] = ctl.gamma_a
    if L.offsets:
        C[:, slot["offset"]] = team.offsets(spec.n)
    return C

def globals_vector(spec: Spec, L: Layout, delta: np.ndarray | None = None) -> np.ndarray:
    """g = [decay, floor, delta] (delta 0 until known)."""
    g = np.zeros(L.ng)
    g[L.slot("globals", "decay")] = spec.controller.decay
    g[L.slot("globals", "floor")] = spec.controller.floor
    if delta is not None:
        g[L.slot("globals", "delta")] = delta
    model = spec.model
    for entry, limits in (("tau_lim", getattr(model, "input_limits", None)),
                          ("u_lim", getattr(model, "velocity_limits", None))):
        sl = L.slot("globals", entry)
        if sl.stop > sl.start:
            g[sl] = [v for _, lo, hi in limits for v in (lo, hi)]
    if L.phi:
        g[L.slot("globals", "phi")] = spec.controller.boundary_layer
    return g
