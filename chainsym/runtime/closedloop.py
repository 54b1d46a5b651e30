"""The closed loop's stiffness along a run, and what its transient costs at t = 0.

``ClosedLoop`` evaluates, for every agent (of a large team: ``check_agents`` of them), the
exact Jacobian of its closed-loop right-hand side with its neighbours held (the artifact's
``closed_loop_<tag>`` function: plant, law, beta' and a_hat', docs/math.md section 12) and
the eigenvalues of that small dense matrix. ``dt * rho`` of the eigenvalue nearest RK4's
stability boundary on its own ray (``rk4_boundary``: 2.785 on the negative real axis, 2.828
on the imaginary axis) says whether the fixed step can follow the closed loop. It runs
before the loop and at recorded samples only, between engine calls: the hot loop is
untouched, and the recorded trajectories do not depend on it.

The mode of the worst eigenvalue is named from its eigenvector's support (the velocity
states u, the estimates a_hat, beta, the configuration) and the mode formulas: velocity
error lambda_max(M~^-1 K), adaptation (u and a_hat together), boundary layer (the robust
law's sat(Y^T v~ / phi) with a rate beyond K / M~), transverse beta', kinematic Delta.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..artifacts.names import CHECKS_FILE
from ..codegen import abi
from .preflight import check_agents, column_blocks

#: the agents a team's checks evaluate along the run (all of a team of at most this many;
#: of a larger one, half evenly spread and half those with the largest initial state)
WATCH_AGENTS = 256

MODES = {
    "velocity": "velocity error (K / M~)",
    "adaptation": "adaptation (Gamma Y^T M~^-1 Y)",
    "boundary": "boundary layer (gamma_a |Y|^2 / phi)",
    "beta": "transverse (beta')",
    "kinematic": "kinematic (Delta's slope)",
}


def _rk4_R(z: np.ndarray) -> np.ndarray:
    return np.abs(1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24)


def _rk4_table(k: int = 361) -> tuple[np.ndarray, np.ndarray]:
    """RK4's stability boundary |R(z)| = 1, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24, along
    rays z = r exp(i theta), theta in [pi/2, pi]: the first r where |R| exceeds 1 (a scan
    in steps of 0.01, then bisection)."""
    th = np.linspace(math.pi / 2, math.pi, k)
    ray = np.exp(1j * th)[:, None]
    r = np.arange(1, 321)[None, :] * 0.01
    bad = _rk4_R(r * ray) > 1 + 1e-12
    first = np.where(bad.any(axis=1), bad.argmax(axis=1), r.size - 1)
    lo, hi = r[0, first] - 0.01, r[0, first]
    ray = ray[:, 0]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        out = _rk4_R(mid * ray) > 1 + 1e-12
        hi, lo = np.where(out, mid, hi), np.where(out, lo, mid)
    return th, lo


_TH, _RB = _rk4_table()


def rk4_boundary(lam: np.ndarray) -> np.ndarray:
    """dt |lambda| at which RK4 stops being stable for an eigenvalue lambda, along its ray:
    2.785 on the negative real axis, 2.828 on the imaginary axis; a growing mode (Re > 0)
    is held to the imaginary axis's value (its growth is the closed loop's own)."""
    th = np.abs(np.angle(lam))
    return np.interp(np.clip(th, math.pi / 2, math.pi), _TH, _RB)


@dataclass(frozen=True)
class Stiff:
    """The worst agent's figures at one instant: dt * rho (rho = |lambda| of the eigenvalue
    nearest the boundary), RK4's boundary on that eigenvalue's ray, the mode's name."""

    t: float
    agent: int
    rho: float
    dt_rho: float
    boundary: float
    mode: str
    amp: float = 1.0            # |R(dt lambda)|: RK4's amplification per step of the mode
    re_dt: float = 0.0          # dt Re(lambda): the mode's own growth per step

    @property
    def ratio(self) -> float:
        return self.dt_rho / self.boundary

    @property
    def beyond(self) -> bool:
        return not self.ratio <= 1.0

    def growth(self) -> float:
        """What RK4 adds to the mode's own growth per step beyond the boundary: log |R(dt
        lambda)| - dt Re(lambda) (0 inside the boundary, where the step follows the mode:
        a closed loop that grows by itself, e.g. with its messages lost, is no step error)."""
        if not self.beyond:
            return 0.0
        return max(0.0, math.log(max(self.amp, 1e-300)) - self.re_dt)

    def step_that_holds(self) -> float:
        """The largest step at which this eigenvalue sits at 80 % of the boundary."""
        return 0.8 * self.boundary / self.rho if self.rho > 0 else math.inf


def load_closed_loop(artifact, law: str):
    """The artifact's closed_loop function of ``law``, or None (an artifact without it)."""
    from ..artifacts.verify import import_casadi
    ca = import_casadi()
    path = artifact.path / CHECKS_FILE
    if not path.is_file():
        return None
    from ..model.vocabulary import LAW_TAGS
    want = f"closed_loop_{LAW_TAGS[law]}"
    try:
        de = ca.FileDeserializer(str(path))
        while True:
            f = de.unpack()
            if f.name() == want:
                return f
    except RuntimeError:
        return None


class ClosedLoop:
    """One run's closed-loop checks: ``at(step)`` evaluates the Jacobians at the run's
    current state S (and outputs xd_out), keeps the peak and returns the worst agent's
    ``Stiff`` (None when it cannot be evaluated)."""

    def __init__(self, run, fn):
        self.run, self.fn = run, fn
        spec, L, art = run.spec, run.L, run.artifact
        from .engine import load_functions
        stages = art.manifest.stage_functions(run.law)
        want = [stages["pre"]] + ([stages["mid"]] if L.dynamic else [])
        self.stage = load_functions(art, want)
        self.pre = self.stage[stages["pre"]]
        self.mid = self.stage[stages["mid"]] if L.dynamic else None
        # a large team: half evenly spread, half the agents with the largest initial state
        self.idx = check_agents(spec.m, np.abs(run.S).max(axis=1) if spec.m else None,
                                limit=WATCH_AGENTS)
        self.transient: dict | None = None   # runtime/transient.py, per agent at t = 0
        self.peak: Stiff | None = None
        self.first: Stiff | None = None
        self.onset: Stiff | None = None      # the first checked instant beyond the boundary
        self.last: dict | None = None       # the last evaluation's per-agent arrays
        self._maps: dict = {}

    def _map(self, f, k: int):
        key = (f.name(), k)
        if key not in self._maps:
            self._maps[key] = f.map(k)
        return self._maps[key]

    def _graph(self, step: int):
        net = self.run.spec.network
        eng = self.run.eng
        if net is not None and getattr(eng, "net", None) is not None:
            return eng.net.graphs[eng.net.graph_at(step)]
        return self.run.graph

    def _coupling(self, G):
        """The graph's (A, b, w = sum_i a_ji + b_j), kept per graph."""
        key = id(G)
        if key not in self._maps:
            A = G.scipy().tocsr()
            self._maps[key] = (A, G.b, np.asarray(A.sum(axis=1)).ravel() + G.b)
        return self._maps[key]

    def evaluate(self, step: int, S: np.ndarray | None = None) -> dict:
        """Per checked agent at step ``step``: J's eigenvalues, sdot and M~."""
        run, L = self.run, self.run.L
        n, m = L.n, run.spec.m
        S = run.S if S is None else S
        t = step * run.dt
        A, b, w = self._coupling(self._graph(step))
        xd, xdd = run.xd_out[:n], run.xd_out[n:]
        idx = np.arange(m) if self.idx is None else self.idx
        # the agents whose z (and z') the checked ones hear: one hop (two for z', which
        # needs the neighbours' e); every agent when all are checked
        if self.idx is None:
            hop1 = hop2 = idx
        else:
            hop1 = np.union1d(idx, A[idx].indices)
            hop2 = np.union1d(hop1, A[hop1].indices) if L.dynamic else hop1

        def stage(f, rows, E=None):
            k = rows.size
            zeros = np.zeros((n, k))
            return np.asarray(self._map(f, k)(*abi.stage_args(
                s=S[rows].T, e=zeros if E is None else E.T, ed=zeros, t=np.full((1, k), t),
                c=run.C[rows].T, g=np.tile(run.glob[:, None], (1, k))))).T      # k x n

        Z = np.zeros((m, n))
        Z[hop2] = stage(self.pre, hop2)
        rows = hop1 if L.dynamic else idx
        r_rows = A[rows] @ Z + np.outer(b[rows], xd)
        if L.dynamic:
            ZD = np.zeros((m, n))
            ZD[hop1] = stage(self.mid, hop1, Z[hop1] * w[hop1][:, None] - r_rows)
            pos = np.searchsorted(hop1, idx)
            r = r_rows[pos]
            rd = A[idx] @ ZD + np.outer(b[idx], xdd)
        else:
            r = r_rows
            rd = np.zeros_like(r)
        ns = L.ns
        out = {"idx": idx, "lam": [], "vec": [], "sdot": [], "M": []}
        for j0, j1 in column_blocks(idx.size, 4096):
            sel = idx[j0:j1]
            k = sel.size
            J, sdot, M = self._map(self.fn, k)(
                S[sel].T, r[j0:j1].T, rd[j0:j1].T, np.full((1, k), t), run.C[sel].T,
                np.tile(run.glob[:, None], (1, k)), w[sel][None, :])
            J = np.asarray(J).reshape(ns, k, ns).transpose(1, 0, 2)
            with np.errstate(all="ignore"):
                ok = np.all(np.isfinite(J), axis=(1, 2))
                Jf = np.where(ok[:, None, None], J, 0.0)
                lam, vec = np.linalg.eig(Jf)
            lam = np.where(ok[:, None], lam, np.nan)
            out["lam"].append(lam)
            out["vec"].append(vec)
            out["sdot"].append(np.asarray(sdot).T)
            out["M"].append(np.asarray(M).T.reshape(k, 2, 2))
        for key in ("lam", "vec", "sdot", "M"):
            out[key] = np.concatenate(out[key]) if out[key] else np.zeros((0,))
        out["r"], out["w"], out["Z"] = r, w[idx], Z[idx]
        out["xd"] = xd.copy()
        return out

    def at(self, step: int, S: np.ndarray | None = None) -> Stiff | None:
        """The worst agent at ``step`` (the run's state S), kept in the peak and onset."""
        st = self.probe(step, S)
        if st is None:
            return None
        if self.first is None:
            self.first = st
        if self.peak is None or st.ratio > self.peak.ratio:
            self.peak = st
        if self.onset is None and st.beyond:
            self.onset = st
        return st

    def probe(self, step: int, S: np.ndarray | None = None) -> Stiff | None:
        """The worst agent at ``step``, not kept."""
        try:
            ev = self.evaluate(step, S)
        except (RuntimeError, ValueError, np.linalg.LinAlgError):
            return None
        self.last = ev
        lam = ev["lam"]
        if lam.size == 0:
            return None
        dt = self.run.dt
        with np.errstate(all="ignore"):
            ratio = dt * np.abs(lam) / rk4_boundary(lam)
        ratio = np.where(np.isfinite(ratio), ratio, -1.0)
        a, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[a, i] < 0:
            return None
        li = lam[a, i]
        s = Stiff(step * dt, int(ev["idx"][a]), float(abs(li)), float(dt * abs(li)),
                  float(rk4_boundary(np.array([li]))[0]),
                  self.mode(li, ev["vec"][a][:, i], ev["M"][a], int(ev["idx"][a])),
                  float(_rk4_R(np.array([dt * li]))[0]), float(dt * li.real))
        return s

    def mode(self, lam: complex, vec: np.ndarray, M: np.ndarray, j: int = 0) -> str:
        """The mode of eigenvalue ``lam`` from its eigenvector's support and the formulas."""
        L = self.run.L
        wgt = np.abs(vec) ** 2
        share = {k: float(wgt[L.slot("state", k)].sum()) for k in ("q", "u", "beta", "a_hat")}
        tot = sum(share.values()) or 1.0
        share = {k: v / tot for k, v in share.items()}
        if L.dynamic and share["u"] + share["a_hat"] >= 0.5:
            lam_K = self._lambda_K(M, j)
            big = lam_K is not None and abs(lam) > 2.0 * lam_K
            if L.law == "adaptive" and (share["a_hat"] >= 0.2 or big
                                        or abs(lam.imag) > 0.5 * abs(lam)):
                return MODES["adaptation"]
            if L.law == "robust" and L.phi and big:
                return MODES["boundary"]
            return MODES["velocity"]
        return MODES["beta"] if share["beta"] >= share["q"] else MODES["kinematic"]

    def _lambda_K(self, M: np.ndarray, j: int) -> float | None:
        """lambda_max(M~^-1 K) of agent j, the velocity-error mode's rate."""
        try:
            K = np.diag(self.run.C[j, self.run.L.slot("consts", "K")])
            ev = np.linalg.eigvals(np.linalg.solve(M.T, K))
            return float(np.max(np.abs(ev)))
        except (np.linalg.LinAlgError, ValueError):
            return None

    def to_dict(self) -> dict:
        """summary.json's ``stiffness`` additions: the peak over the checked instants."""
        p = self.peak
        extra = {"transient": self.transient} if self.transient is not None else {}
        if p is None:
            return {"closed_loop": None, **extra}
        names = self.run.spec.agents.names
        first = self.first
        return {"closed_loop": {
            "peak_dt_rho": p.dt_rho, "peak_rho": p.rho, "boundary": p.boundary,
            "mode": p.mode, "agent": names[p.agent], "t": p.t, "ok": not p.beyond,
            "initial_dt_rho": first.dt_rho if first else None,
            "initial_mode": first.mode if first else None,
            "initial_agent": names[first.agent] if first else None}, **extra}
