"""The interpreter engine: the compiled driver's algorithm in CasADi's virtual machine, for
machines without a C compiler (``--backend vm``)."""

from __future__ import annotations

import numpy as np

from ..artifacts.cache import Artifact
from ..artifacts.verify import import_casadi
from ..codegen import abi
from ..codegen.layout import Layout
from .engine import NONFINITE, OK, OUTSIDE, RunResult, Switching, load_functions
from .exchange import NetExchange, NetSetup
from .graph import CSRGraph


class VMEngine(Switching):
    """The same algorithm in CasADi's interpreter: one MX Function advances the whole team
    one RK4 step (the per-agent stage functions mapped over the agents, the neighbour sums
    as sparse products with the graph Laplacian), so Python is entered once per step. With
    the network exchange the stage functions are called stage by stage and the exchange is
    NetExchange's (NumPy), the compiled driver's rules."""

    #: model.domain (abi.domain_checks) is tested here after every step, as in the driver
    tests_domain = True

    def __init__(self, artifact: Artifact, law: str, layout: Layout, graph: CSRGraph,
                 consts: np.ndarray, glob: np.ndarray, dt: float, threads: int = 1,
                 domain=(), network: NetSetup | None = None):
        ca = import_casadi()
        # model.domain as (state index, lo, hi): tested after every step, as in the driver
        self.dom = (np.array([d[0] for d in domain], dtype=int),
                    np.array([d[1] for d in domain])[:, None],
                    np.array([d[2] for d in domain])[:, None]) if domain else None
        stages = artifact.manifest.stage_functions(law)
        fns = load_functions(artifact, ["leader", *stages.values()])
        m, L = graph.m, layout
        self.layout, self.m, self.dt = layout, m, dt
        self.g = ca.DM(np.asarray(glob, dtype=float))
        self.leader = fns["leader"]
        self.f = {k: fns[v].map(m) for k, v in stages.items() if k != "gam"} if m else {}
        self.C = ca.DM(np.asarray(consts, dtype=float).T)           # nc x m
        self.G = ca.repmat(self.g, 1, m)
        self.net = network
        self._graphs = list(network.graphs) if network is not None else [graph]
        self._fns: dict[int, tuple] = {}        # by id of the graph
        self.nx = (NetExchange(network, L.n, L.dynamic)
                   if network is not None and network.exchanges else None)
        self._use_graph(0)

    def _use_graph(self, g: int) -> None:
        if self.nx is not None:
            self.nx.set_graph(g)
        elif id(self._graphs[g]) not in self._fns:     # one build per distinct graph
            self._fns[id(self._graphs[g])] = self._build(self._graphs[g])
        self._gi = g

    def _args(self, Xs, E, ED, T):
        return abi.stage_args(s=Xs, e=E, ed=ED, t=T, c=self.C, g=self.G)

    def _build(self, graph: CSRGraph) -> tuple:
        """The step and output Functions of the ideal exchange over ``graph``."""
        ca = import_casadi()
        L, m, dt, g, f, leader = self.layout, self.m, self.dt, self.g, self.f, self.leader
        X, y, t = ca.MX.sym("X", L.ns, m), ca.MX.sym("y", L.nd), ca.MX.sym("t")
        if m:
            A = graph.scipy().tocsc()
            lap = np.asarray(A.sum(axis=1)).ravel() + graph.b      # sum_i a_ji + b_j
            # E (n x m) = Z diag(lap) - Z A^T - x_d b^T: the driver's sums
            LT = ca.DM(ca.Sparsity.diag(m), lap) - _dm_sparse(A.T.tocsc())
            bT = ca.DM(graph.b.reshape(1, m))
            zero = ca.DM.zeros(L.n, m)

            def exchange(Z, xd):
                return ca.mtimes(Z, LT) - ca.mtimes(xd, bT)

        def stage(Xs, ys, ts):
            kd, xd, xdd = leader(ys, ts, g)
            if not m:
                return ca.MX(L.ns, 0), kd, xd, xdd, None, None
            T = ca.repmat(ts, 1, m)
            E = exchange(f["pre"](*self._args(Xs, zero, zero, T)), xd)
            if not L.dynamic:
                return f["mid"](*self._args(Xs, E, zero, T)), kd, xd, xdd, E, zero
            ED = exchange(f["mid"](*self._args(Xs, E, zero, T)), xdd)
            return f["post"](*self._args(Xs, E, ED, T)), kd, xd, xdd, E, ED

        th, t1 = t + 0.5 * dt, t + dt
        K1, D1, _, xdd1, _, _ = stage(X, y, t)
        K2, D2, *_ = stage(X + 0.5 * dt * K1, y + 0.5 * dt * D1, th)
        K3, D3, *_ = stage(X + 0.5 * dt * K2, y + 0.5 * dt * D2, th)
        K4, D4, *_ = stage(X + dt * K3, y + dt * D3, t1)
        step = ca.Function("vm_step", [X, y, t],
                           [X + dt / 6 * (K1 + 2 * K2 + 2 * K3 + K4),
                            y + dt / 6 * (D1 + 2 * D2 + 2 * D3 + D4), xdd1])
        _, _, xd, xdd, E, ED = stage(X, y, t)
        outs = [xd, xdd]
        if m:
            outs.append(f["out"](*self._args(X, E, ED, ca.repmat(t, 1, m))))
        return step, ca.Function("vm_out", [X, y, t], outs)

    def _net_sums(self, k: int, st: int, Xs, ys, ts: float, count: bool):
        """The leader's derivative, x_d, x_d' and the neighbour sums (E, ED) of one stage
        with the network exchange."""
        L, m, nx = self.layout, self.m, self.nx
        kd, xd, xdd = (np.asarray(v).ravel() for v in self.leader(ys, ts, self.g))
        nx.put_leader(k, st, xd, xdd)
        T = np.full((1, m), ts)
        zero = np.zeros((L.n, m))
        Z = np.asarray(self.f["pre"](*self._args(Xs, zero, zero, T)))
        nx.put(k, st, 0, Z)
        E = nx.exchange(k, st, 0, Z, xd, count)
        if not L.dynamic:
            return kd, xd, xdd, E, zero
        ZD = np.asarray(self.f["mid"](*self._args(Xs, E, zero, T)))
        nx.put(k, st, 1, ZD)
        return kd, xd, xdd, E, nx.exchange(k, st, 1, ZD, xdd, count)

    def _net_stage(self, k: int, st: int, Xs, ys, ts: float):
        """One stage with the network exchange: the state's and the leader's derivatives
        and x_d'."""
        kd, _, xdd, E, ED = self._net_sums(k, st, Xs, ys, ts, True)
        T = np.full((1, self.m), ts)
        f = self.f["post"] if self.layout.dynamic else self.f["mid"]
        return np.asarray(f(*self._args(Xs, E, ED, T))), kd, xdd

    def _step(self, k: int, X: np.ndarray, y: np.ndarray):
        """One RK4 step from step k: (X, y) at step k + 1 and x_d' at step k."""
        dt = self.dt
        t = k * dt
        if self.nx is None or not self.m:
            Xn, yn, xdd = self._fns[id(self._graphs[self._gi])][0](X, y, t)
            return np.asarray(Xn).reshape(X.shape), np.asarray(yn).ravel(), \
                np.asarray(xdd).ravel()
        K1, D1, xdd1 = self._net_stage(k, 0, X, y, t)
        K2, D2, _ = self._net_stage(k, 1, X + 0.5 * dt * K1, y + 0.5 * dt * D1, t + 0.5 * dt)
        K3, D3, _ = self._net_stage(k, 2, X + 0.5 * dt * K2, y + 0.5 * dt * D2, t + 0.5 * dt)
        K4, D4, _ = self._net_stage(k, 3, X + dt * K3, y + dt * D3, (k + 1) * dt)
        return (X + dt / 6 * (K1 + 2 * K2 + 2 * K3 + K4),
                y + dt / 6 * (D1 + 2 * D2 + 2 * D3 + D4), xdd1)

    def _outputs(self, k: int, X: np.ndarray, y: np.ndarray):
        t = k * self.dt
        if self.nx is None or not self.m:
            res = self._fns[id(self._graphs[self._gi])][1](X, y, t)
            return [np.asarray(r) for r in res]
        _, xd, xdd, E, ED = self._net_sums(k, 0, X, y, t, False)
        T = np.full((1, self.m), t)
        return [xd, xdd, np.asarray(self.f["out"](*self._args(X, E, ED, T)))]

    @property
    def lost(self) -> int:
        return self.nx.lost if self.nx is not None else 0

    def _run_piece(self, step0: int, nsteps: int, S: np.ndarray, sd: np.ndarray,
                   out: np.ndarray, xd_out: np.ndarray, xd_dot_max: np.ndarray) -> RunResult:
        n = self.layout.n
        X = S.T.copy()                    # ns x m
        y = sd.copy()
        for it in range(nsteps):
            X, y, xdd = self._step(step0 + it, X, y)
            np.maximum(xd_dot_max, np.abs(xdd), out=xd_dot_max)
            if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
                S[:] = X.T
                sd[:] = y
                bad = np.where(~np.all(np.isfinite(X), axis=0))[0]
                return RunResult(NONFINITE, step0 + it + 1, int(bad[0]) if bad.size else -1)
            if self.dom is not None:
                k, lo, hi = self.dom
                Xk = X[k]
                outside = np.any((Xk < lo) | (Xk > hi), axis=0)
                if outside.any():
                    S[:] = X.T
                    sd[:] = y
                    return RunResult(OUTSIDE, step0 + it + 1, int(np.argmax(outside)))
        S[:] = X.T
        sd[:] = y
        res = self._outputs(step0 + nsteps, X, y)
        xd, xdd = (np.asarray(r).ravel() for r in res[:2])
        np.maximum(xd_dot_max, np.abs(xdd), out=xd_dot_max)
        xd_out[:n], xd_out[n:] = xd, xdd
        if self.m:
            out[:] = np.asarray(res[2]).T
        return RunResult(OK, -1, -1)


def _dm_sparse(M):
    """A scipy CSC matrix as a sparse CasADi DM."""
    ca = import_casadi()
    M = M.tocsc()
    M.sort_indices()
    sp_ = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.astype(np.int64).tolist(),
                      M.indices.astype(np.int64).tolist())
    return ca.DM(sp_, M.data.astype(float))


