"""The workloads: specs for m agents, chainsym's engines set up from them, the plain inputs
(graph, initial state, constants) that the NumPy and hand-C implementations take, and the
uniform reset/run/state wrappers the timing loop drives."""

from __future__ import annotations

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


def spec_of(d: dict):
    """The validated Spec of a spec document (chainsym's public loader, given YAML text)."""
    from chainsym.pipeline import load_spec
    return load_spec(yaml.safe_dump(d))


def make_spec(*args, **kwargs):
    return spec_of(team_dict(*args, **kwargs))


def cache_root(root: str | None = None) -> Path:
    """chainsym's artifact cache: ``root``, else $CHAINSYM_GENERATED or generated/, relative
    paths taken from the checkout's top."""
    from chainsym.artifacts.names import default_root
    r = Path(root) if root else default_root()
    return r if r.is_absolute() else ROOT / r


def layout(artifact, law: str):
    """The positional layout of ``law``'s vectors in ``artifact`` (named entries:
    ``Layout.slot(part, name)``)."""
    return artifact.manifest.layout(law)


def leader_only_graph():
    """The graph of a team of no agents: a run that integrates the leader alone."""
    from chainsym.runtime.graph import CSRGraph
    z = np.zeros(0, dtype=np.int64)
    return CSRGraph(0, np.zeros(1, dtype=np.int64), z, np.zeros(0), np.zeros(0))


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
    from chainsym.runtime.simulate import globals_vector, leader_velocity_bound
    spec = make_spec(None)
    L = layout(artifact, "kinematic")
    return leader_velocity_bound(artifact, "kinematic", L, spec, int(round(t_final / dt)), dt,
                                 globals_vector(spec, L))


@dataclass
class DynCase:
    """Plain inputs of one dynamic-law scenario (handc/dynamic.c): the graph, the per-agent
    parameters in chainsym's constants order, the initial state in its state order (the
    velocities u as the spec gives them: 0 until matched), the leader."""
    law: str
    m: int
    rowptr: np.ndarray
    col: np.ndarray
    w: np.ndarray
    b: np.ndarray
    par: np.ndarray          # m x 12: mass, inertia, R, L, eps, K1, K2, Gamma1, Gamma2,
                             #         a_bar1, a_bar2, gamma_a
    S0: np.ndarray           # m x ns: X, Y, theta, u1, u2, beta (, a_hat1, a_hat2)
    sd0: np.ndarray          # 3
    decay: float
    floor: float
    delta: np.ndarray        # 3
    phi: float               # boundary layer (robust)
    matched: bool            # simulation.initial_velocity == "matched"
    gamma3: float = P_BOUND
    p_amp: float = P_AMP
    vd: float = VD
    w_amp: float = W_AMP
    w_freq: float = W_FREQ


def dyn_case_from_spec(spec, delta, law: str) -> DynCase:
    """The hand C's inputs of a dynamic-law run of the paper robot, read from the Spec's
    agents and controller (not from chainsym's packed vectors)."""
    from chainsym.runtime.graph import build_csr
    names = [p for p, _ in spec.model.parameters]
    model = spec.model
    if (sorted(names) != ["I", "L", "R", "m"] or model.disturbance_bound != 0
            or model.input_limits or model.disturbance_force is not None):
        raise ValueError("handc/dynamic.c is the paper robot (parameters m, I, R, L; rho = 0; "
                         "no input limits, no disturbance force)")
    ctl = spec.controller
    g = build_csr(spec.graph, spec.m)
    at = [names.index(p) for p in ("m", "I", "R", "L")]
    par = np.array([[a.parameters[k] for k in at] + list(a.eps) + list(ctl.K[:2]) + list(ctl.Gamma)
                    + list(a.a_bar) + [ctl.gamma_a] for a in spec.agents], dtype=float)
    S0 = np.array([list(a.init) + [0.0, 0.0] + list(a.beta0)
                   + (list(a.a_hat0) if law == "adaptive" else []) for a in spec.agents],
                  dtype=float)
    return DynCase(law, spec.m, g.rowptr, g.col, g.w, g.b, par, S0,
                   np.array(spec.leader.init, dtype=float), ctl.decay, ctl.floor,
                   np.asarray(delta, dtype=float), float(ctl.boundary_layer),
                   spec.simulation.initial_velocity == "matched")


CAR = ROOT / "specs" / "car-like.yaml"
CAR_VD, CAR_W_AMP = 0.5, -0.3          # leader u1 = 0.5, u2 = -0.3 sin t
CAR_BOX = [[-1, 1], [-1, 1], [-0.3, 0.3], [-0.3, 0.3]]     # X, Y, theta, phi


def car_dict(m: int, graph: str = "ring", delta: list[float] | None = None,
             dt: float = 1e-3, t_final: float = 1.0, record_every: int = 1000) -> dict:
    """specs/car-like.yaml with m generated agents on a ring (or the degree-4 random graph)
    under the kinematic law; the text handc/car.c hard-codes is checked first."""
    d = yaml.safe_load(CAR.read_text())
    model = d["model"]
    assert model["chained"]["state"] == ["X", "tan(phi)/(l*cos(theta)**3)", "tan(theta)", "Y"]
    assert model["kinematics"] == {"X": "u1*cos(theta)", "Y": "u1*sin(theta)",
                                   "theta": "u1*tan(phi)/l", "phi": "u2"}, model["kinematics"]
    assert "disturbances" not in model and "velocity_limits" not in model, model
    assert d["leader"]["velocities"] == {"u1": "0.5", "u2": "-0.3*sin(t)"}, d["leader"]
    d["team"] = {"count": int(m), "initial": {"seed": 1, "box": CAR_BOX}}
    if graph == "ring":
        d["graph"] = {"kind": "ring", "leader": {"r1": 1.0}}
    else:
        d["graph"] = {"kind": "random", "degree": 4, "seed": 1, "leader": {"r1": 1.0}}
    d["controller"]["law"] = "kinematic"
    if delta is not None:
        d["controller"]["delta"] = [float(v) for v in delta]
    d["simulation"].update(dt=dt, t_final=t_final, record_every=record_every)
    return d


@dataclass
class CarCase:
    """Plain inputs of the car-like robot's kinematic scenario (handc/car.c)."""
    m: int
    rowptr: np.ndarray
    col: np.ndarray
    w: np.ndarray
    b: np.ndarray
    par: np.ndarray          # m x 3: l, eps1, eps2
    S0: np.ndarray           # m x 6: X, Y, theta, phi, beta1, beta2
    sd0: np.ndarray          # 4
    decay: float
    floor: float
    delta: np.ndarray        # 4
    gamma: np.ndarray        # 4 (no disturbances: 0)
    l_d: float               # the leader's wheelbase (the model's l)
    th_max: float
    ph_max: float
    vd: float = CAR_VD
    w_amp: float = CAR_W_AMP


def car_case_from_spec(spec, delta) -> CarCase:
    """The hand C's inputs of a kinematic run of the car-like robot, read from the Spec."""
    from chainsym.runtime.graph import build_csr
    names = [p for p, _ in spec.model.parameters]
    dom = {k: (lo, hi) for k, lo, hi in spec.model.domain}
    if spec.n != 4 or "l" not in names or set(dom) != {"theta", "phi"} or any(
            lo != -hi for lo, hi in dom.values()):
        raise ValueError("handc/car.c is the car-like robot (n = 4, parameter l, a symmetric "
                         "domain in theta and phi)")
    il = names.index("l")
    g = build_csr(spec.graph, spec.m)
    par = np.array([[a.parameters[il]] + list(a.eps) for a in spec.agents], dtype=float)
    S0 = np.array([list(a.init) + list(a.beta0) for a in spec.agents], dtype=float)
    ctl = spec.controller
    return CarCase(spec.m, g.rowptr, g.col, g.w, g.b, par, S0,
                   np.array(spec.leader.init, dtype=float), ctl.decay, ctl.floor,
                   np.asarray(delta, dtype=float), np.zeros(4),
                   float(dict(spec.model.parameters)["l"]), dom["theta"][1], dom["phi"][1])


class ChainsymRun:
    """chainsym's engine for a spec, set up as chainsym.runtime.simulate does."""

    def __init__(self, spec, artifact, law: str, delta, threads: int = 1,
                 dt: float | None = None):
        from chainsym.runtime.engines import make_engine
        from chainsym.runtime.exchange import net_setup
        from chainsym.runtime.graph import build_csr
        from chainsym.runtime.initial import constants, globals_vector, initial_state
        L = layout(artifact, law)
        self.L, self.m, self.n = L, spec.m, spec.n
        graph = build_csr(spec.graph, spec.m)
        C = constants(spec, L)
        glob = globals_vector(spec, L, np.asarray(delta, dtype=float))
        self.S = initial_state(spec, L)
        self.sd = np.array(spec.leader.init, dtype=float)
        self.dt = spec.simulation.dt if dt is None else dt
        self.eng = make_engine(artifact, law, L, graph, C, glob, self.dt, threads=threads,
                               network=net_setup(spec, graph))
        self.out = np.zeros((spec.m, L.nout))
        self.xd_out = np.zeros(2 * spec.n)
        self.xd_max = np.zeros(spec.n)
        res = self.run(0, 0)
        if L.dynamic and spec.simulation.initial_velocity == "matched":
            self.S[:, L.slot("state", "u")] = self.out[:, L.slot("out", "u_cmd")]
            res = self.run(0, 0)
        if res.status != 0:
            raise RuntimeError(f"chainsym engine failed at set-up: {res}")

    def run(self, step0: int, nsteps: int):
        return self.eng.run(step0, nsteps, self.S, self.sd, self.out, self.xd_out, self.xd_max)

    def kin_state(self) -> np.ndarray:
        """m x 4: X, Y, theta, beta."""
        L = self.L
        return np.concatenate([self.S[:, L.slot("state", "q")],
                               self.S[:, L.slot("state", "beta")]], axis=1)


def rel_err(a: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(a - ref)) / max(np.max(np.abs(ref)), 1e-300))


# ---- uniform wrappers for the timing loop: reset() to the initial state, run(n) to advance
# n steps from step 0, state() as m x 4 (X, Y, theta, beta)

class EngineImpl:
    """chainsym's CompiledEngine or VMEngine: one run() call advances n steps. state():
    X, Y, theta, beta, or (full) the law's whole state."""

    def __init__(self, cr, full: bool = False):
        self.cr = cr
        self.full = full
        self.m = cr.m
        self.S0, self.sd0 = cr.S.copy(), cr.sd.copy()

    def reset(self) -> None:
        self.cr.S[:] = self.S0
        self.cr.sd[:] = self.sd0
        self.cr.xd_max[:] = 0.0

    def run(self, n: int) -> None:
        res = self.cr.run(0, n)
        if res.status != 0:
            raise RuntimeError(f"chainsym engine stopped: {res}")

    def state(self) -> np.ndarray:
        return self.cr.S.copy() if self.full else self.cr.kin_state()


class HandImpl:
    """handc.HandC or handc.DynHandC (its state() in chainsym's layout)."""

    def __init__(self, h):
        self.h = h
        self.m = h.m
        self.S0, self.sd0 = h.S.copy(), h.sd.copy()

    def reset(self) -> None:
        self.h.S[:] = self.S0
        self.h.sd[:] = self.sd0

    def run(self, n: int) -> None:
        if self.h.run(0, n) != 0:
            raise RuntimeError("hand C: non-finite state")

    def state(self) -> np.ndarray:
        return self.h.state()


class NumpyImpl:
    def __init__(self, nk, dt: float):
        self.nk, self.dt = nk, dt
        self.m = nk.case.m

    def reset(self) -> None:
        self.nk.S = self.nk.case.S0.T.copy()
        self.nk.sd = self.nk.case.sd0.copy()

    def run(self, n: int) -> None:
        self.nk.run(0, n, self.dt)
        if not np.all(np.isfinite(self.nk.S)):
            raise RuntimeError("numpy: non-finite state")

    def state(self) -> np.ndarray:
        return self.nk.state()
