"""How fast beta turns: the kinematic law's beta' at t = 0 and over the recorded samples.

Both evaluate the kinematic law's ``mid`` stage function, mapped over blocks of at most
MAP_COLUMNS (agent, sample) columns (preflight.py), so that no call holds more than a
bounded array whatever the team size; each column is evaluated alone, so the blocks change
no figure. A team of more than CHECK_AGENTS agents is evaluated at ``check_agents`` of them:
half evenly spread, half those with the largest |e_j| / eps_j^2 (G^-1 scales like 1/eps^2,
docs/math.md, section 12: small eps or large errors make beta spin fast).
"""

from __future__ import annotations

import numpy as np

from ..codegen import abi
from . import preflight
from .preflight import check_agents, column_blocks


def _kinematic(artifact, L, C):
    """The kinematic layout and the constants C (of layout L) in it."""
    Lk = artifact.manifest.layout("kinematic")
    Ck = np.zeros((C.shape[0], Lk.nc))
    for name in Lk.names("consts"):
        Ck[:, Lk.slot("consts", name)] = C[:, L.slot("consts", name)]
    return Lk, Ck


def _chosen(E: np.ndarray, Ck: np.ndarray, Lk) -> np.ndarray | None:
    """check_agents by |e_j| / min(eps_j)^2 (None: every agent)."""
    m = E.shape[0]
    if check_agents(m) is None:
        return None
    eps = Ck[:, Lk.slot("consts", "eps")].min(axis=1)
    with np.errstate(all="ignore"):
        return check_agents(m, np.linalg.norm(E, axis=1) / (eps * eps))


def beta_rate(artifact, fns, spec, L, graph, S, C, glob, out, xd_out) -> float:
    """max |beta'| over the agents at t = 0, from the kinematic law (inf when any is not
    finite)."""
    from .initial import globals_vector
    n = spec.n
    Lk, Ck = _kinematic(artifact, L, C)
    z = out[:, L.slot("out", "z")]
    if L.offsets:                       # the exchanged quantity is z - c (formation offsets)
        z = z - C[:, L.slot("consts", "offset")]
    E = graph.exchange(z, xd_out[:n])
    idx = _chosen(E, Ck, Lk)
    if idx is not None:
        E, Ck, S = E[idx], Ck[idx], S[idx]
    m = S.shape[0]
    Sk = np.zeros((m, Lk.ns))
    for name in Lk.names("state"):
        Sk[:, Lk.slot("state", name)] = S[:, L.slot("state", name)]
    gk = globals_vector(spec, Lk, glob[L.slot("globals", "delta")])
    mid_f = fns[artifact.manifest.stage_functions("kinematic")["mid"]]
    beta = Lk.slot("state", "beta")
    best, finite, size = 0.0, True, 0
    for j0, j1 in column_blocks(m):
        K = j1 - j0
        sdot = np.asarray(mid_f.map(K)(*abi.stage_args(
            s=Sk[j0:j1].T, e=E[j0:j1].T, ed=np.zeros((n, K)), t=np.zeros((1, K)),
            c=Ck[j0:j1].T, g=np.tile(gk[:, None], (1, K)))))
        rate = np.abs(sdot[beta])
        size += rate.size
        finite = finite and bool(np.all(np.isfinite(rate)))
        if rate.size and finite:
            best = max(best, float(np.max(rate)))
    return best if size and finite else float("inf")


def beta_steps(run, data: dict) -> tuple[float, float]:
    """(max |beta'| dt, the time it occurs) over every recorded sample: beta' of the
    kinematic law at the recorded (q or x, beta) with the recorded z and x_d exchanged over
    the graph (the same stage function as the check at t = 0). Non-finite samples (the
    last of a run that blew up) are skipped."""
    spec, artifact, L = run.spec, run.artifact, run.L
    n, m = spec.n, spec.m
    t = data["t"]
    if t.size == 0:
        return 0.0, 0.0
    N = t.size
    Lk, Ck_all = _kinematic(artifact, L, run.C)
    mid_f = run.fns[artifact.manifest.stage_functions("kinematic")["mid"]]
    beta, qs = Lk.slot("state", "beta"), Lk.slot("state", "q")
    q = data["q"] if spec.is_form_a else data["x"]
    per = max(1, preflight.MAP_COLUMNS // max(1, m))  # samples per block (small teams)
    smax = np.zeros(N)
    for k0 in range(0, N, per):
        k1 = min(N, k0 + per)
        E = np.stack([run.graph.exchange(data["z"][k], data["xd"][k]) for k in range(k0, k1)])
        idx = _chosen(E[0], Ck_all, Lk) if k1 == k0 + 1 else None
        agents = np.arange(m) if idx is None else idx
        Ck = Ck_all[agents]
        for j0, j1 in column_blocks(agents.size):
            B, J, sel = k1 - k0, j1 - j0, agents[j0:j1]
            K = B * J
            Sk = np.zeros((B, J, Lk.ns))
            Sk[:, :, qs] = q[k0:k1, sel]
            Sk[:, :, beta] = data["beta"][k0:k1, sel]
            with np.errstate(all="ignore"):
                sdot = np.asarray(mid_f.map(K)(*abi.stage_args(
                    s=Sk.reshape(K, -1).T, e=E[:, sel].reshape(K, -1).T,
                    ed=np.zeros((n, K)), t=np.repeat(t[k0:k1], J)[None, :],
                    c=np.tile(Ck[j0:j1], (B, 1)).T, g=np.tile(run.glob[:, None], (1, K)))))
            rate = np.abs(sdot[beta]).reshape(-1, B, J)
            rate = np.where(np.isfinite(rate), rate, 0.0).max(axis=(0, 2))
            smax[k0:k1] = np.maximum(smax[k0:k1], rate)
    i = int(np.argmax(smax))
    if smax[i] > 0.0:
        return float(smax[i]) * run.dt, float(t[i])
    return 0.0, 0.0
