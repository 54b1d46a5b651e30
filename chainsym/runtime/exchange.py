"""What the engines need of the network block (docs/math.md, section 13).

``NetSetup`` holds the graphs of the schedule as CSR data with the step each comes into
force, and the delay, loss, noise and seed of the network exchange. ``segments`` cuts a run
of steps where the graph in force changes; the engines switch graphs between those pieces
(the compiled driver by pointing its problem at the next graph, so its hot loop never tests
for a switch). ``NetExchange`` is the network exchange in NumPy for the interpreter backend:
the same rules, the same counter-based numbers (``words``) as the compiled driver.
"""

from __future__ import annotations

import bisect

from dataclasses import dataclass

import numpy as np

from ..model.spec import Spec
from .graph import CSRGraph
from .network import graphs_in_force

GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = (np.uint64(v) for v in (30, 27, 31, 11))
TWO_PI = 6.283185307179586


def _mix(x: np.ndarray) -> np.ndarray:
    x = x ^ (x >> _S30)
    x = x * _M1
    x = x ^ (x >> _S27)
    x = x * _M2
    return x ^ (x >> _S31)


def keys(seed: int, k: int, st: int, links: np.ndarray) -> np.ndarray:
    """The keys of exchange (k, st) for the given link numbers (uint64 arithmetic mod 2^64)."""
    with np.errstate(over="ignore"):
        h = _mix(_mix(np.array([seed], dtype=np.uint64) + GOLDEN)
                 ^ (np.array([k], dtype=np.uint64) + GOLDEN))
        return _mix(h ^ (np.asarray(links, dtype=np.uint64) * np.uint64(4)
                         + np.uint64(st) + GOLDEN))


def uniforms(key: np.ndarray, i: int) -> np.ndarray:
    """Word i of each key as a uniform in [0, 1)."""
    with np.errstate(over="ignore"):
        w = _mix(key + np.uint64(i + 1) * GOLDEN)
    return (w >> _S11).astype(np.float64) * 2.0 ** -53


def normals(key: np.ndarray, comp: int) -> np.ndarray:
    """The standard normal of component ``comp`` for each key (Box-Muller)."""
    r = np.sqrt(-2.0 * np.log(1.0 - uniforms(key, 2 * comp + 1)))
    return r * np.cos(TWO_PI * uniforms(key, 2 * comp + 2))


@dataclass(frozen=True)
class NetSetup:
    graphs: tuple[CSRGraph, ...]     # graph 0 is spec.graph
    starts: tuple[int, ...]          # the step from which each is in force (starts[0] = 0)
    exchanges: bool                  # the network exchange (delay, loss or noise given)
    delay: int = 0                   # D, in steps
    loss: float = 0.0
    noise: float = 0.0
    seed: int = 0

    def graph_at(self, step: int) -> int:
        """The index of the graph in force at ``step``."""
        return bisect.bisect_right(self.starts, step) - 1      # O(log) in the schedule

    def segments(self, step0: int, nsteps: int):
        """(first step, steps, graph index) of the pieces of [step0, step0 + nsteps) over
        which one graph is in force."""
        end, s = step0 + nsteps, step0
        while s < end:
            g = self.graph_at(s)
            nxt = self.starts[g + 1] if g + 1 < len(self.starts) else end
            n = min(end, nxt) - s
            yield s, n, g
            s += n

    @property
    def max_links(self) -> int:
        return max(G.n_edges for G in self.graphs) + self.graphs[0].m


def net_setup(spec: Spec, graph: CSRGraph) -> NetSetup | None:
    """The engines' view of spec.network (None for an ideal, fixed network)."""
    net = spec.network
    if net is None:
        return None
    starts, graphs = zip(*graphs_in_force(spec, graph))
    return NetSetup(tuple(graphs), tuple(int(s) for s in starts), net.exchanges,
                    net.history_steps(spec.simulation.dt, spec.simulation.t_final),
                    float(net.loss or 0.0),
                    float(net.noise or 0.0), int(net.seed))


class NetExchange:
    """The network exchange in NumPy (the interpreter backend's), with the compiled
    driver's state: the delay's ring of every agent's stage values, each link's held
    values and the stage's deliveries."""

    def __init__(self, net: NetSetup, n: int, dynamic: bool):
        self.net, self.n, self.dynamic = net, n, dynamic
        m = net.graphs[0].m
        self.m = m
        self.nv = 2 * n if dynamic else n
        D = net.delay
        self.hist = np.zeros((D + 1, 4, self.nv, m)) if D > 0 else None
        self.lhist = np.zeros((D + 1, 4, 2 * n)) if D > 0 else None
        self.held = np.zeros((net.max_links, self.nv))
        self.lheld = np.zeros((m, self.nv))
        self.dlv = np.ones(net.max_links, dtype=bool)
        self.lost = 0
        self.reset_step = 0
        self.g = 0

    def set_graph(self, g: int) -> None:
        self.g = g
        self.reset_step = self.net.starts[g]

    def put(self, k: int, st: int, part: int, Z: np.ndarray) -> None:
        """Agents' values (n x m) of stage st into the ring (every slot at step 0 stage 0)."""
        if self.hist is None:
            return
        rows = slice(part * self.n, (part + 1) * self.n)
        if k == 0 and st == 0:
            self.hist[:, :, rows, :] = Z
        else:
            self.hist[k % (self.net.delay + 1), st, rows, :] = Z

    def put_leader(self, k: int, st: int, xd: np.ndarray, xdd: np.ndarray) -> None:
        if self.lhist is None:
            return
        v = np.concatenate([xd, xdd])
        if k == 0 and st == 0:
            self.lhist[:] = v
        else:
            self.lhist[k % (self.net.delay + 1), st] = v

    def exchange(self, k: int, st: int, part: int, Z: np.ndarray, xcur: np.ndarray,
                 count: bool) -> np.ndarray:
        """E (n x m) of exchange (k, st): part 0 from z and x_d, part 1 from z' and x_d'."""
        net, n, m = self.net, self.n, self.m
        G = net.graphs[self.g]
        D = net.delay
        if D > 0:
            r = (k + 1) % (D + 1)
            Zs = self.hist[r, st, part * n:(part + 1) * n, :]
            xs = self.lhist[r, st, part * n:(part + 1) * n]
        else:
            Zs, xs = Z, np.asarray(xcur, dtype=float)
        P = G.n_edges
        nl = P + m
        first = k == self.reset_step and st == 0
        draws = (not first and net.loss > 0.0 and part == 0) or net.noise > 0.0
        kk = keys(net.seed, k, st, np.arange(nl)) if draws else None
        if part == 0:
            if first or not net.loss > 0.0:
                dl = np.ones(nl, dtype=bool)
            else:
                dl = ~(uniforms(kk, 0) < net.loss)
            dl[P:] |= G.b == 0.0           # unpinned agents: the leader's values, no draw
            self.dlv[:nl] = dl
            if count:
                self.lost += int(np.count_nonzero(~dl))
        dl = self.dlv[:nl]
        cols = slice(part * n, (part + 1) * n)
        sent = np.concatenate([Zs[:, G.col].T, np.broadcast_to(xs, (m, n))])   # nl x n
        if net.noise > 0.0:
            noise = np.stack([normals(kk, part * n + c) for c in range(n)], axis=1)
            pinned = np.concatenate([np.ones(P, dtype=bool), G.b != 0.0])
            sent = sent + np.where(pinned[:, None], net.noise * noise, 0.0)
        held = np.concatenate([self.held[:P, cols], self.lheld[:, cols]])
        held[dl] = sent[dl]
        self.held[:P, cols] = held[:P]
        self.lheld[:, cols] = held[P:]
        # e_j = b_j (z_j - held_leader) + sum_p w_p (z_j - held_p), in the driver's order
        E = G.b[None, :] * (Z - held[P:].T)
        rows = np.repeat(np.arange(m), np.diff(G.rowptr))
        terms = G.w[None, :] * (Z[:, rows] - held[:P].T)
        # the driver adds the terms of a row one after the other
        for off in range(int(np.max(np.diff(G.rowptr), initial=0))):
            idx = G.rowptr[:-1] + off
            has = idx < G.rowptr[1:]
            E[:, has] = E[:, has] + terms[:, idx[has]]
        return E
