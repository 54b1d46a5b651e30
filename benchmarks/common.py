"""Shared set-up for the benchmark: specs for m agents, chainsym engines, the plain inputs
(graph, initial state, constants) that the NumPy and hand-C implementations take."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "specs" / "paper-unicycle.yaml"

# The scenario the NumPy and C implementations hard-code in closed form (checked against the
# spec text in paper_dict, so a changed spec fails loudly instead of benchmarking nonsense).
P_AMP, P_BOUND = 0.2, 0.2             # P = 0.2 sin t, |P| <= 0.2
VD, W_AMP, W_FREQ = 0.3, 0.7215, 0.3  # leader u1 = 0.3, u2 = 0.7215 cos(0.3 t)


def paper_dict() -> dict:
    d = yaml.safe_load(PAPER.read_text())
    model = d["model"]
    assert model["disturbances"]["P"] == {"expr": "0.2*sin(t)", "bound": 0.2}, model
    assert d["leader"]["velocities"] == {"u1": "0.3", "u2": "0.7215*cos(0.3*t)"}, d["leader"]
    assert model["chained"]["state"] == ["-theta", "X*cos(theta) + Y*sin(theta)",
                                         "-X*sin(theta) + Y*cos(theta)"]
    return d


def team_dict(m: int | None, graph: str = "ring", eps: float = 0.3, law: str = "kinematic",
              delta: list[float] | None = None, dt: float | None = None,
              t_final: float | None = None, record_every: int | None = None) -> dict:
    """The paper spec's YAML with m generated agents (m None keeps the paper's five)."""
    d = paper_dict()
    if m is not None:
        d["team"] = {"count": int(m), "initial": {"seed": 1, "box": [[-2, 2], [-2, 2], [-1, 1]]}}
        if graph == "ring":
            d["graph"] = {"kind": "ring", "leader": {"r1": 1.0}}
        else:
            d["graph"] = {"kind": "random", "degree": 4, "seed": 1, "leader": {"r1": 1.0}}
    d["controller"]["eps"] = eps
    d["controller"]["law"] = law
    if delta is not None:
        d["controller"]["delta"] = [float(v) for v in delta]
    if dt is not None:
        d["simulation"]["dt"] = dt
    if t_final is not None:
        d["simulation"]["t_final"] = t_final
    if record_every is not None:
        d["simulation"]["record_every"] = record_every
    return d


def make_spec(*args, **kwargs):
    from chainsym.specfile import load_spec_text
    return load_spec_text(yaml.safe_dump(team_dict(*args, **kwargs)), source="<benchmark>")


@dataclass
class Case:
    """Plain inputs of one scenario, shared by every implementation."""
    m: int
    rowptr: np.ndarray
    col: np.ndarray
    w: np.ndarray
    b: np.ndarray
    eps: np.ndarray          # m
    S0: np.ndarray           # m x 4: X, Y, theta, beta
    sd0: np.ndarray          # 3
    decay: float
    floor: float
    delta: np.ndarray        # 3
    gamma3: float = P_BOUND
    p_amp: float = P_AMP
    vd: float = VD
    w_amp: float = W_AMP
    w_freq: float = W_FREQ


def case_from_spec(spec, delta) -> Case:
    from chainsym.runtime.graph import build_csr
    g = build_csr(spec.graph, spec.m)
    S0 = np.array([list(a.init) + list(a.beta0) for a in spec.agents], dtype=float)
    eps = np.array([a.eps[0] for a in spec.agents], dtype=float)
    return Case(spec.m, g.rowptr, g.col, g.w, g.b, eps, S0,
                np.array(spec.leader.init, dtype=float), spec.controller.decay,
                spec.controller.floor, np.asarray(delta, dtype=float))


def ring_case(m: int, delta, eps: float = 0.3, seed: int = 1) -> Case:
    """The ring scenario of team_dict(m) built with NumPy alone (no chainsym, no spec): the same
    initial states (same generator draw) and the same CSR graph as chainsym builds."""
    d = paper_dict()
    lo, hi = np.array([[-2, -2, -1], [2, 2, 1]], dtype=float)
    q0 = np.random.default_rng(seed).uniform(lo, hi, size=(m, 3))
    S0 = np.concatenate([q0, np.zeros((m, 1))], axis=1)
    j = np.arange(m)
    if m >= 3:
        nb = np.stack([(j - 1) % m, (j + 1) % m], axis=1)
        nb.sort(axis=1)
        col = nb.ravel().astype(np.int64)
        rowptr = np.arange(0, 2 * m + 1, 2, dtype=np.int64)
    elif m == 2:
        col, rowptr = np.array([1, 0], dtype=np.int64), np.array([0, 1, 2], dtype=np.int64)
    else:
        col, rowptr = np.zeros(0, dtype=np.int64), np.zeros(2, dtype=np.int64)
    w = np.ones(col.size)
    b = np.zeros(m)
    b[0] = 1.0
    sm = d["controller"]["smoothing"]
    return Case(m, rowptr, col, w, b, np.full(m, eps), S0, np.array(d["leader"]["q0"], float),
                float(sm["decay"]), float(sm["floor"]), np.asarray(delta, dtype=float))


def leader_delta(artifact, t_final: float = 20.0, dt: float = 1e-3) -> np.ndarray:
    """delta: auto of the paper scenario (max |x_d'| over the grid), computed once by chainsym
    and then given explicitly so that every implementation and every dt solves one ODE."""
    from chainsym.runtime.simulate import leader_velocity_bound
    spec = make_spec(None)
    L = artifact.manifest.layout("kinematic")
    glob = np.zeros(L.ng)
    glob[0], glob[1] = spec.controller.decay, spec.controller.floor
    return leader_velocity_bound(artifact, "kinematic", L, spec, int(round(t_final / dt)), dt,
                                 glob)


class ChainsymRun:
    """chainsym's engine for a spec, set up as chainsym.runtime.simulate does."""

    def __init__(self, spec, artifact, law: str, delta, threads: int = 1,
                 dt: float | None = None):
        from chainsym.runtime.engine import make_engine
        from chainsym.runtime.graph import build_csr
        from chainsym.runtime.simulate import constants, initial_state
        L = artifact.manifest.layout(law)
        self.L, self.m, self.n = L, spec.m, spec.n
        graph = build_csr(spec.graph, spec.m)
        C = constants(spec, L)
        glob = np.zeros(L.ng)
        glob[0], glob[1] = spec.controller.decay, spec.controller.floor
        glob[2:2 + spec.n] = delta
        self.S = initial_state(spec, L)
        self.sd = np.array(spec.leader.init, dtype=float)
        self.dt = spec.simulation.dt if dt is None else dt
        self.eng = make_engine(artifact, law, L, graph, C, glob, self.dt, threads=threads)
        self.out = np.zeros((spec.m, L.nout))
        self.xd_out = np.zeros(2 * spec.n)
        self.xd_max = np.zeros(spec.n)
        res = self.run(0, 0)
        if L.dynamic and spec.simulation.initial_velocity == "matched":
            self.S[:, L.off_u:L.off_u + 2] = self.out[:, 2 * spec.n + 2:2 * spec.n + 4]
            res = self.run(0, 0)
        if res.status != 0:
            raise RuntimeError(f"chainsym engine failed at set-up: {res}")

    def run(self, step0: int, nsteps: int):
        return self.eng.run(step0, nsteps, self.S, self.sd, self.out, self.xd_out, self.xd_max)

    def kin_state(self) -> np.ndarray:
        """m x 4: X, Y, theta, beta."""
        L = self.L
        return np.concatenate([self.S[:, :L.nq], self.S[:, L.off_beta:L.off_beta + 1]], axis=1)


def rel_err(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a - ref)) / max(np.max(np.abs(ref)), 1e-300))


def fmt_ns(x: float) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    if x >= 1e4:
        return f"{x:,.0f}"
    return f"{x:.0f}" if x >= 100 else f"{x:.1f}"
