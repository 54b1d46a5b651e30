"""The checks made before a run's loop: invertible dynamics and the stiffness estimate.

``check_invertible`` refuses a team whose M~(q) or B~(q) is singular somewhere it samples;
``stiffness_estimate`` bounds the fastest closed-loop rate (docs/math.md, section 12) and, when dt
times that rate is beyond RK4's stable range, gives the step and smoothing floor to try.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..codegen.layout import Layout
from ..errors import SpecError
from ..model.spec import Spec
from .graph import CSRGraph
from .outcome import Advice

#: configurations sampled per parameter set by ``check_invertible`` (q in [-2, 2], seed 0)
INVERTIBILITY_SAMPLES = 256
#: dt * rate beyond which the stiffness estimate warns (RK4's real-axis limit is ~2.785)
STABLE_DT_RATE = 2.5
#: agents (columns) per CasADi call of a mapped stage function in the checks: bounds the
#: arrays of one call; each column is evaluated alone, so the blocks change no figure
MAP_COLUMNS = 1 << 16
#: teams of more agents: the heuristic checks (the stiffness estimate's gamma, beta's turn
#: rate) evaluate this many of them (``check_agents``), not all
CHECK_AGENTS = 1 << 16


def column_blocks(m: int, size: int | None = None):
    """(j0, j1) blocks of at most ``size`` (MAP_COLUMNS) of the agents 0..m-1."""
    size = size or MAP_COLUMNS
    return ((j0, min(m, j0 + size)) for j0 in range(0, m, size))


def check_agents(m: int, score: np.ndarray | None = None,
                 limit: int = CHECK_AGENTS) -> np.ndarray | None:
    """The agents a heuristic check evaluates: None (every agent) for m <= limit, else at
    most ``limit`` sorted indices, half evenly spread over the team and half those with the
    largest ``score`` (NaN counted as the largest)."""
    if m <= limit:
        return None
    half = limit // 2
    even = np.unique(np.linspace(0, m - 1, half).round().astype(np.int64))
    if score is None:
        return even
    key = np.where(np.isnan(score), np.inf, score)
    top = np.argpartition(key, m - half)[m - half:]
    return np.union1d(even, top)


@dataclass(frozen=True)
class Stiffness:
    rate: float                 # estimated fastest closed-loop rate (1/s)
    dt_rate: float              # dt * rate; RK4's real-axis limit is about 2.785
    suggested_dt: float
    suggested_floor: float | None
    ok: bool

    def advice(self) -> Advice | None:
        """The warning to give, or None when dt is within the stable range."""
        if self.ok:
            return None
        return Advice("stiffness", self.dt_rate, self.rate, self.suggested_dt,
                      self.suggested_floor)

    def to_dict(self) -> dict:
        """summary.json's ``stiffness``."""
        return {"dt_rate": self.dt_rate, "rate": self.rate, "ok": self.ok}


def stiffness_estimate(graph: CSRGraph, gamma: np.ndarray, delta: np.ndarray, decay: float,
                       floor: float, t_final: float, dt: float) -> Stiffness:
    """docs/math.md, section 12: in z the kinematic closed loop is z_j' = -(e_j + Delta_j) + phi~_j,
    whose slope at e = 0 is (gamma + delta) / sqrt(exp(-decay t) + floor), largest at t_final;
    times the coupling bound max_j (2 d_j + b_j)."""
    lam = max(graph.gershgorin_bound(), 1e-12)
    smooth = math.exp(-decay * t_final) + floor
    slope = float(np.max(gamma + delta)) / math.sqrt(smooth) if smooth > 0 else math.inf
    rate = lam * (1.0 + slope)
    dt_rate = dt * rate
    from ..model.limits import nice_step
    suggested_dt = nice_step(t_final, 2.0 / rate) if rate > 0 else dt
    denom = 2.0 / (dt * lam) - 1.0
    floor_needed = (float(np.max(gamma + delta)) / denom) ** 2 if denom > 0 else None
    return Stiffness(rate, dt_rate, suggested_dt, floor_needed, dt_rate <= STABLE_DT_RATE)


def turn_rate_advice(turn: float, dt: float, t_final: float | None = None) -> Advice | None:
    """The warning when beta' at t = 0 turns beta more than 0.5 rad per step (the step
    suggested divides ``t_final`` when given)."""
    if turn * dt > 0.5:
        from ..model.limits import nice_step
        step = 0.2 / turn if t_final is None else nice_step(t_final, 0.2 / turn)
        return Advice("turn rate", turn * dt, turn, step)
    return None


#: radians per step of beta beyond which a run's later transient is reported
LATE_TURN_PER_STEP = 1.0


def turn_step_advice(turn: float, dt: float, t: float) -> Advice | None:
    """The warning when beta' at a recorded sample (time t) turns beta more than
    LATE_TURN_PER_STEP rad per step."""
    if turn * dt > LATE_TURN_PER_STEP:
        return Advice("turn rate", turn * dt, turn, 0.2 / turn, t=t)
    return None


def check_invertible(spec: Spec, L: Layout, C: np.ndarray, fns: dict) -> None:
    """The dynamic laws solve with M~(q) and B~(q): refuse a team for which either is singular
    somewhere in the sampled configurations (q in [-2, 2] cut to model.domain, and the
    agents' initial states,
    with every agent's own parameters). A determinant that changes sign between samples
    vanishes in between, where the law would divide by zero (e.g. a B(q) with a cos(theta)
    row is singular at theta = pi/2)."""
    f = fns.get("matrices")
    if not L.dynamic or f is None or spec.m == 0:
        return
    P = C[:, :L.n_params]
    if np.all(P == P[0]):
        params, first = P[:1], np.array([0])
    else:
        params, first = np.unique(P, axis=0, return_index=True)
    K = INVERTIBILITY_SAMPLES
    rng = np.random.default_rng(0)
    from ..derivation.derive import domain_box
    lo, hi = domain_box(spec.model, 2.0)
    Q = rng.uniform(lo[:, None], hi[:, None], (L.nq, K))
    Q[:, 0] = spec.agents[0].init[:L.nq]
    names = spec.model.configuration
    for k, j in sorted(enumerate(first), key=lambda kj: kj[1]):
        Qj = Q.copy()
        Qj[:, 0] = spec.agents[j].init[:L.nq]
        z2, zq = np.zeros((2, K)), np.zeros((L.nq, K))
        out = f.map(K)(Qj, z2, zq, z2, z2, np.tile(params[k][:, None], (1, K)))
        for label, idx, path in (("B~", 3, "model.dynamics.input_matrix"),
                                 ("M~", 0, "model.dynamics.mass_matrix")):
            A = np.asarray(out[idx])
            with np.errstate(all="ignore"):
                # det / (|row 1| |row 2|), without products that could overflow
                r1, r2 = np.hypot(A[0], A[2]), np.hypot(A[1], A[3])
                sine = (A[0] / r1) * (A[3] / r2) - (A[2] / r1) * (A[1] / r2)
            who = f"agent {spec.agents[j].name}'s parameters"
            where = lambda i: ", ".join(f"{n} = {Qj[a, i]:.3g}"          # noqa: E731
                                        for a, n in enumerate(names))
            hint = ("give dynamics whose M and B are invertible for every configuration "
                    "(`chainsym check` shows min |det B~| and |det M~|), or simulate with "
                    "--law kinematic, which does not use them")
            finite = np.all(np.isfinite(A), axis=0)
            if not finite.all():
                i = int(np.argmin(finite))
                raise SpecError(path, f"{label} is not finite at {where(i)} with {who}; the "
                                f"{L.law} law needs its inverse", hint)
            tiny = ~(np.abs(sine) > 1e-12)
            flip = np.flatnonzero(np.sign(sine) != np.sign(sine[0]))
            if tiny.any() or flip.size:
                i = int(np.argmax(tiny)) if tiny.any() else int(flip[0])
                what = (f"is singular at {where(i)}" if tiny.any() else
                        f"is singular somewhere in the state space: det {label} changes sign "
                        f"between {where(0)} and {where(i)}")
                raise SpecError(path, f"{label} {what} (with {who}); the {L.law} law "
                                f"divides by it", hint)
