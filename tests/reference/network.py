"""network: the misbehaving network of docs/math.md, section 13, re-implemented from the
text alone: the graph in force from the schedule, the links and their numbering, the
delay's stage rule, loss with hold, noise and the counter-based random numbers.

``NetworkExchange`` replaces the ideal exchange e = H z - b x_d in the right-hand sides
(laws.kinematic_rhs / dynamic_rhs take it as ``exchange``); the simulator tells it which
exchange (step k, RK4 stage s) the next call is with ``at(k, s)``. Calls for an exchange
already made (the record at t_k and stage 0 of step k hear the same thing) return what it
heard then, so no draw and no held value changes twice.
"""

from __future__ import annotations

import math

import numpy as np

# ---- random numbers: every draw a function of (seed, k, s, p), arithmetic modulo 2^64 ----
U64 = np.uint64
GOLDEN = 0x9E3779B97F4A7C15
_MIX1, _MIX2 = U64(0xBF58476D1CE4E5B9), U64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = U64(30), U64(27), U64(31), U64(11)


def mix(x: np.ndarray) -> np.ndarray:
    """The finaliser of docs/math.md, section 13, elementwise on a uint64 array."""
    x = np.asarray(x, dtype=U64)
    x = x ^ (x >> _S30)
    x = x * _MIX1
    x = x ^ (x >> _S27)
    x = x * _MIX2
    return x ^ (x >> _S31)


def _u64(v) -> np.ndarray:
    """v (a Python int or an int array) modulo 2^64 as a uint64 array."""
    if isinstance(v, (int, np.integer)):
        return np.array([int(v) % 2 ** 64], dtype=U64)
    return np.asarray(v).astype(U64)


def keys(seed: int, k: int, s: int, p: np.ndarray) -> np.ndarray:
    """key = mix(mix(mix(seed + g) ^ (k + g)) ^ (4 p + s + g)) for every link p."""
    g = U64(GOLDEN)
    a = mix(_u64(seed) + g)
    b = mix(a ^ (_u64(k) + g))
    p = _u64(np.asarray(p, dtype=np.int64))
    return mix(b ^ (U64(4) * p + _u64(s) + g))


def words(key: np.ndarray, count: int) -> np.ndarray:
    """word i = mix(key + (i + 1) g), i = 0..count-1: shape (links, count)."""
    i = np.arange(1, count + 1, dtype=U64)
    return mix(key[:, None] + i[None, :] * U64(GOLDEN))


def uniform(w: np.ndarray) -> np.ndarray:
    """U(w) = (w >> 11) 2^-53, in [0, 1), exactly."""
    return (w >> _S11).astype(np.float64) * 2.0 ** -53


def normal(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    """sqrt(-2 ln(1 - U1)) cos(2 pi U2) (Box-Muller, one value of a pair)."""
    return np.sqrt(-2.0 * np.log(1.0 - u1)) * np.cos(2.0 * math.pi * u2)


# ---- graphs ------------------------------------------------------------------------------
def adjacency(graph: dict, names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) of a graph mapping (edges, or kind ring/path/star/complete): A[to, from] = w."""
    m = len(names)
    idx = {nm: i for i, nm in enumerate(names)}
    directed = bool(graph.get("directed", False))
    if "edges" in graph:
        edges = [(idx[e[0]], idx[e[1]], float(e[2]) if len(e) > 2 else 1.0)
                 for e in graph["edges"]]
    else:
        kind = graph["kind"]
        if kind == "path":
            edges = [(i, i + 1, 1.0) for i in range(m - 1)]
        elif kind == "ring":
            edges = [(i, i + 1, 1.0) for i in range(m - 1)] + ([(m - 1, 0, 1.0)] if m >= 3
                                                                else [])
        elif kind == "star":
            edges = [(0, j, 1.0) for j in range(1, m)]
        elif kind == "complete":
            edges = [(i, j, 1.0) for i in range(m) for j in range(m)
                     if i != j and (directed or i < j)]
        else:
            raise NotImplementedError(f"reference graphs: no kind {kind!r}")
    A = np.zeros((m, m))
    for fr, to, w in edges:
        A[to, fr] = w
        if not directed:
            A[fr, to] = w
    b = np.array([float((graph.get("leader") or {}).get(nm, 0.0)) for nm in names])
    return A, b


def first_step(t: float, dt: float) -> int:
    """The first step k with k dt >= t, up to 1e-9 dt."""
    k = 0
    while k * dt < t - 1e-9 * dt:
        k += 1
    return k


class _Links:
    """One graph's links: link p = p-th (receiver j, sender i) pair, sorted by j then i;
    the leader's link to agent j is P + j (for b_j > 0)."""

    def __init__(self, A: np.ndarray, b: np.ndarray):
        self.recv, self.send = np.nonzero(A)           # row-major: by j, then by i
        self.w = A[self.recv, self.send]
        self.P = self.recv.size
        self.pinned = np.flatnonzero(b > 0)
        self.b = b
        self.ids = np.concatenate([np.arange(self.P), self.P + self.pinned])
        # the ideal exchange over this graph: e = H z - b x_d
        self.H = np.diag(A.sum(axis=1)) - A + np.diag(b)


class NetworkExchange:
    """What every agent hears at each exchange, for a spec with a network block."""

    def __init__(self, spec: dict, names: list[str], offset: np.ndarray, dt: float,
                 steps: int):
        net = spec.get("network") or {}
        self.names, self.offset, self.dt, self.steps = names, offset, dt, steps
        self.exchanges = any(net.get(key) is not None for key in ("delay", "loss", "noise"))
        self.D = int(round(float(net.get("delay") or 0.0) / dt))
        self.loss = float(net.get("loss") or 0.0)
        self.sigma = float(net.get("noise") or 0.0)
        self.seed = int(net.get("seed") or 0)
        plan = [(0, spec["graph"])] + [(first_step(float(e["t"]), dt), e)
                                       for e in net.get("schedule") or []]
        self.plan = [(k, _Links(*adjacency(g, names))) for k, g in plan]
        self.k, self.s = 0, 0
        self.graph: _Links | None = None
        self.history: dict = {}                 # (k, s) -> (z - c, x_d[, z', x_d'])
        self.heard: dict = {}                   # (k, s, which) -> e
        self.messages = 0
        self.lost_count = 0

    # which exchange the next calls are
    def at(self, k: int, s: int) -> None:
        self.k, self.s = k, s
        current = [links for start, links in self.plan if start <= k][-1]
        if current is not self.graph:              # a switch: held values start afresh
            self.graph = current
            self.held = [None, None]               # z (and z'), x_d (and x_d') per link
            self.fresh = True

    def _sent(self, which: int, values: np.ndarray, xd: np.ndarray):
        """The senders' values this exchange carries: those of (k - D, s), or of (0, 0)
        before step D."""
        self.history.setdefault((self.k, self.s), [None, None])[which] = (values, xd)
        src = (self.k - self.D, self.s) if self.k >= self.D else (0, 0)
        for key in [key for key in self.history if key[0] < self.k - self.D - 1 and key != (0, 0)]:
            del self.history[key]
        return self.history[src][which]

    def _draw(self, n: int) -> None:
        """Loss and noise of every link at this exchange (the first after t = 0 or after a
        switch always delivered); counted for the steps simulated."""
        g = self.graph
        key = keys(self.seed, self.k, self.s, g.ids)
        w = words(key, 1 + 4 * n)
        lost = uniform(w[:, 0]) < self.loss
        if self.fresh:
            lost[:] = False
            self.fresh = False
        self.lost = lost
        c = np.arange(2 * n)
        self.noise = self.sigma * normal(uniform(w[:, 2 * c + 1]), uniform(w[:, 2 * c + 2]))
        if self.k < self.steps:
            self.messages += lost.size
            self.lost_count += int(lost.sum())

    def _exchange(self, which: int, zc: np.ndarray, xd: np.ndarray) -> np.ndarray:
        g = self.graph
        n = zc.shape[1]
        if not self.exchanges:                      # a schedule alone: the ideal exchange
            return g.H @ zc - g.b[:, None] * xd[None, :]
        if which == 0:
            self._draw(n)
        values, lead = self._sent(which, zc, xd)
        sent = np.concatenate([values[g.send], np.broadcast_to(lead, (g.pinned.size, n))])
        sent = sent + self.noise[:, which * n:(which + 1) * n]
        held = self.held[which]
        held = sent if held is None else np.where(self.lost[:, None], held, sent)
        self.held[which] = held
        e = np.zeros_like(zc)
        np.add.at(e, g.recv, g.w[:, None] * (zc[g.recv] - held[:g.P]))
        pin = g.pinned
        e[pin] += g.b[pin, None] * (zc[pin] - held[g.P:])
        return e

    def _cached(self, which: int, values: np.ndarray, xd: np.ndarray) -> np.ndarray:
        key = (self.k, self.s, which)
        if key not in self.heard:
            if which == 1 and (self.k, self.s, 0) not in self.heard:
                raise RuntimeError("z' exchanged before z")
            self.heard = {k: v for k, v in self.heard.items() if k[0] >= self.k - 1}
            self.heard[key] = self._exchange(which, values, xd)
        return self.heard[key]

    def first(self, zc: np.ndarray, xd: np.ndarray) -> np.ndarray:
        """e_j = sum_i a_ji (z_j - c_j - held z_i - c_i) + b_j (z_j - c_j - held x_d)."""
        return self._cached(0, zc, xd)

    def second(self, z_dot: np.ndarray, xd_dot: np.ndarray) -> np.ndarray:
        """The dynamic laws' e' from z' and x_d', the same messages (loss) as first()."""
        return self._cached(1, z_dot, xd_dot)
