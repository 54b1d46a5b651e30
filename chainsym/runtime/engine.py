"""Engines that advance the whole team: the compiled C driver, or CasADi's interpreter.

Both take the same arrays: S (m x ns) agent states, sd (nd) leader state, per-agent constants
C (m x nc), globals g, and the sparse graph; ``run`` advances ``nsteps`` RK4 steps from step
index ``step0`` and leaves the recorded outputs of the final time in ``out`` (m x nout) and
``xd_out`` (x_d, x_d'). Python is entered once per call, never per agent or per stage.

CasADi is imported when an artifact is loaded (a one-line BuildError when it cannot be);
an artifact that does not load is reported as a damaged cache entry, a BuildError.
"""

from __future__ import annotations

import ctypes as C
import os
from dataclasses import dataclass

import numpy as np

from ..artifacts.cache import Artifact
from ..artifacts.names import LIB, VM_FILE
from ..artifacts.verify import brief, elf_problem, import_casadi
from ..codegen import abi
from ..codegen.layout import Layout
from ..errors import BuildError
from .graph import CSRGraph

OK, NONFINITE = abi.STATUS["OK"], abi.STATUS["NONFINITE"]   # run's status codes
OUTSIDE = abi.STATUS["OUTSIDE"]                              # left model.domain

_int = C.c_longlong
_dp = C.POINTER(C.c_double)
_ip = C.POINTER(_int)
_Problem = abi.ctypes_problem()


@dataclass
class RunResult:
    status: int
    bad_step: int
    bad_agent: int


def _ptr(a: np.ndarray, kind=_dp):
    return a.ctypes.data_as(kind)


def damaged(artifact: Artifact, what: str) -> BuildError:
    """The error for a cache entry whose artifact does not load."""
    vm = " --backend vm" if artifact.backend == "vm" else ""
    return BuildError(f"the cache entry {artifact.path} is damaged: {what}",
                      f"rebuild it with chainsym generate SPEC --force{vm} (SPEC being the "
                      f"spec named {artifact.manifest.spec_name!r})")


def load_functions(artifact: Artifact, names=None) -> dict:
    """The emitted functions (all, or those in ``names``) as CasADi Functions: from the
    compiled library through casadi.external, or deserialised for the interpreter."""
    ca = import_casadi()
    man = artifact.manifest
    wanted = set(man.functions if names is None else names)
    if artifact.backend == "compiled":
        lib = str(artifact.path / LIB)
        problem = elf_problem(artifact.path / LIB)
        if problem:
            raise damaged(artifact, f"{lib} does not load: {problem}")
        fns = {}
        for name, info in man.functions.items():
            if name in wanted:
                try:
                    fns[name] = ca.external(info.symbol, lib)
                except RuntimeError as exc:
                    raise damaged(artifact, f"{lib}: function {name} does not load: "
                                            f"{brief(exc)}") from exc
        return fns
    vm = artifact.path / VM_FILE
    fns = {}
    try:
        de = ca.FileDeserializer(str(vm))
        for name in man.function_order:      # the file holds them in this order
            f = de.unpack()
            if name in wanted:
                fns[name] = f
    except RuntimeError as exc:
        raise damaged(artifact, f"{vm} does not deserialise: {brief(exc)}") from exc
    return fns


class CompiledEngine:
    """The law's compiled run function (codegen/c/driver.c with the law's kernels)."""

    def __init__(self, artifact: Artifact, law: str, layout: Layout, graph: CSRGraph,
                 consts: np.ndarray, glob: np.ndarray, dt: float, threads: int = 1,
                 domain=()):
        # model.domain is compiled into the kernels (abi.c_domain); ``domain`` is unused here
        lib = artifact.path / LIB
        problem = elf_problem(lib)           # a truncated library would crash the process
        if problem:
            raise damaged(artifact, f"{lib} does not load: {problem}")
        try:
            self.lib = C.CDLL(os.fspath(lib))
            kern = artifact.manifest.kernel(law)
            work, run = getattr(self.lib, kern.work), getattr(self.lib, kern.run)
        except (OSError, AttributeError) as exc:
            raise damaged(artifact, f"{lib} does not load: {brief(exc)}") from exc
        self.layout = layout
        problem = abi.info_problem(self.lib, law, layout, kern)
        if problem:
            raise damaged(artifact, f"{lib}: {problem}")
        m = graph.m
        consts = np.asarray(consts, dtype=np.float64).reshape(m, layout.nc)
        self.glob = np.ascontiguousarray(glob, dtype=np.float64)
        rowptr = np.ascontiguousarray(graph.rowptr, dtype=np.int64)
        col = np.ascontiguousarray(graph.col if graph.col.size else np.zeros(1, np.int64),
                                   dtype=np.int64)
        w = np.ascontiguousarray(graph.w if graph.w.size else np.zeros(1), dtype=np.float64)
        b = np.ascontiguousarray(graph.b if graph.b.size else np.zeros(1), dtype=np.float64)
        # the driver takes the constants as structure of arrays (nc x m)
        c = np.ascontiguousarray(consts.T) if consts.size else np.zeros(1)
        # keep every array the C side points to alive for the lifetime of the engine
        self._keep = [rowptr, col, w, b, c, self.glob]
        P = _Problem()
        P.m, P.dt = m, dt
        P.rowptr, P.col, P.w, P.b = _ptr(rowptr, _ip), _ptr(col, _ip), _ptr(w), _ptr(b)
        P.c, P.g = _ptr(c), _ptr(self.glob)
        P.threads = max(1, int(threads))
        self.P = P
        work.restype = _int
        work.argtypes = [C.POINTER(_Problem)]
        self.work = np.zeros(int(work(C.byref(P))))
        self._run = run
        self._run.restype = C.c_int
        self._run.argtypes = abi.run_argtypes(_Problem)

    def run(self, step0: int, nsteps: int, S: np.ndarray, sd: np.ndarray, out: np.ndarray,
            xd_out: np.ndarray, xd_dot_max: np.ndarray) -> RunResult:
        for a in (S, sd, out, xd_out, xd_dot_max):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError("engine arrays must be C-contiguous float64")
        bs, ba = _int(-1), _int(-1)
        status = self._run(C.byref(self.P), step0, nsteps, _ptr(S), _ptr(sd), _ptr(self.work),
                           _ptr(out), _ptr(xd_out), _ptr(xd_dot_max), C.byref(bs),
                           C.byref(ba))
        return RunResult(int(status), int(bs.value), int(ba.value))


class VMEngine:
    """The same algorithm in CasADi's interpreter: one MX Function advances the whole team
    one RK4 step (the per-agent stage functions mapped over the agents, the neighbour sums
    as sparse products with the graph Laplacian), so Python is entered once per step."""

    def __init__(self, artifact: Artifact, law: str, layout: Layout, graph: CSRGraph,
                 consts: np.ndarray, glob: np.ndarray, dt: float, threads: int = 1,
                 domain=()):
        ca = import_casadi()
        # model.domain as (state index, lo, hi): tested after every step, as in the driver
        self.dom = (np.array([d[0] for d in domain], dtype=int),
                    np.array([d[1] for d in domain])[:, None],
                    np.array([d[2] for d in domain])[:, None]) if domain else None
        stages = artifact.manifest.stage_functions(law)
        fns = load_functions(artifact, ["leader", *stages.values()])
        m, L = graph.m, layout
        self.layout, self.m, self.dt = layout, m, dt
        g = ca.DM(np.asarray(glob, dtype=float))
        X, y, t = ca.MX.sym("X", L.ns, m), ca.MX.sym("y", L.nd), ca.MX.sym("t")
        leader = fns["leader"]
        if m:
            f = {k: fns[v].map(m) for k, v in stages.items() if k != "gam"}
            C = ca.DM(np.asarray(consts, dtype=float).T)           # nc x m
            G = ca.repmat(g, 1, m)
            A = graph.scipy().tocsc()
            lap = np.asarray(A.sum(axis=1)).ravel() + graph.b      # sum_i a_ji + b_j
            # E (n x m) = Z diag(lap) - Z A^T - x_d b^T: the driver's sums
            LT = ca.DM(ca.Sparsity.diag(m), lap) - _dm_sparse(A.T.tocsc())
            bT = ca.DM(graph.b.reshape(1, m))
            zero = ca.DM.zeros(L.n, m)

            def exchange(Z, xd):
                return ca.mtimes(Z, LT) - ca.mtimes(xd, bT)

            def args(Xs, E, ED, T):
                return abi.stage_args(s=Xs, e=E, ed=ED, t=T, c=C, g=G)

        def stage(Xs, ys, ts):
            kd, xd, xdd = leader(ys, ts, g)
            if not m:
                return ca.MX(L.ns, 0), kd, xd, xdd, None, None
            T = ca.repmat(ts, 1, m)
            E = exchange(f["pre"](*args(Xs, zero, zero, T)), xd)
            if not L.dynamic:
                return f["mid"](*args(Xs, E, zero, T)), kd, xd, xdd, E, zero
            ED = exchange(f["mid"](*args(Xs, E, zero, T)), xdd)
            return f["post"](*args(Xs, E, ED, T)), kd, xd, xdd, E, ED

        th, t1 = t + 0.5 * dt, t + dt
        K1, D1, _, xdd1, _, _ = stage(X, y, t)
        K2, D2, *_ = stage(X + 0.5 * dt * K1, y + 0.5 * dt * D1, th)
        K3, D3, *_ = stage(X + 0.5 * dt * K2, y + 0.5 * dt * D2, th)
        K4, D4, *_ = stage(X + dt * K3, y + dt * D3, t1)
        self.step = ca.Function("vm_step", [X, y, t],
                                [X + dt / 6 * (K1 + 2 * K2 + 2 * K3 + K4),
                                 y + dt / 6 * (D1 + 2 * D2 + 2 * D3 + D4), xdd1])
        _, _, xd, xdd, E, ED = stage(X, y, t)
        outs = [xd, xdd]
        if m:
            outs.append(f["out"](*args(X, E, ED, ca.repmat(t, 1, m))))
        self.outputs = ca.Function("vm_out", [X, y, t], outs)

    def run(self, step0: int, nsteps: int, S: np.ndarray, sd: np.ndarray, out: np.ndarray,
            xd_out: np.ndarray, xd_dot_max: np.ndarray) -> RunResult:
        dt, n = self.dt, self.layout.n
        X = S.T.copy()                    # ns x m
        y = sd.copy()
        for it in range(nsteps):
            Xn, yn, xdd = self.step(X, y, (step0 + it) * dt)
            np.maximum(xd_dot_max, np.abs(np.asarray(xdd).ravel()), out=xd_dot_max)
            X = np.asarray(Xn).reshape(X.shape)
            y = np.asarray(yn).ravel()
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
        res = self.outputs(X, y, (step0 + nsteps) * dt)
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


def make_engine(artifact: Artifact, *args, **kwargs):
    cls = CompiledEngine if artifact.backend == "compiled" else VMEngine
    return cls(artifact, *args, **kwargs)
