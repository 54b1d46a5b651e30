"""Engines that advance the whole team: the compiled C driver, or CasADi's interpreter.

Both take the same arrays: S (m x ns) agent states, sd (nd) leader state, per-agent constants
C (m x nc), globals g, and the sparse graph; ``run`` advances ``nsteps`` RK4 steps from step
index ``step0`` and leaves the recorded outputs of the final time in ``out`` (m x nout) and
``xd_out`` (x_d, x_d'). Python is entered once per call, never per agent or per stage.
"""

from __future__ import annotations

import ctypes as C
import os
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..build.cache import LIB, VM_FILE, Artifact
from ..emit.layout import Layout
from .graph import CSRGraph

OK, NONFINITE, FAIL, NOMEM = 0, 1, 2, 3

_int = C.c_longlong
_dp = C.POINTER(C.c_double)
_ip = C.POINTER(_int)


class _Problem(C.Structure):
    """cs_problem of build/driver.c"""
    _fields_ = [("m", _int), ("dt", C.c_double), ("rowptr", _ip), ("col", _ip), ("w", _dp),
                ("b", _dp), ("c", _dp), ("g", _dp), ("threads", C.c_int)]


@dataclass
class RunResult:
    status: int
    bad_step: int
    bad_agent: int


def _ptr(a: np.ndarray, kind=_dp):
    return a.ctypes.data_as(kind)


def load_functions(artifact: Artifact, names=None) -> dict[str, ca.Function]:
    """The emitted functions (all, or those in ``names``) as CasADi Functions: from the
    compiled library through casadi.external, or deserialised for the interpreter."""
    man = artifact.manifest
    wanted = set(man["functions"] if names is None else names)
    if artifact.backend == "compiled":
        lib = str(artifact.path / LIB)
        return {name: ca.external(info["symbol"], lib)
                for name, info in man["functions"].items() if name in wanted}
    de = ca.FileDeserializer(str(artifact.path / VM_FILE))
    fns = {}
    for name in man["function_order"]:      # the file holds them in this order
        f = de.unpack()
        if name in wanted:
            fns[name] = f
    return fns


class CompiledEngine:
    """The law's compiled run function (build/driver.c with the law's kernels)."""

    def __init__(self, artifact: Artifact, law: str, layout: Layout, graph: CSRGraph,
                 consts: np.ndarray, glob: np.ndarray, dt: float, threads: int = 1):
        self.lib = C.CDLL(os.fspath(artifact.path / LIB))
        kern = artifact.manifest["kernels"][law]
        self.layout = layout
        info = getattr(self.lib, kern["info"])
        info.restype = None
        info.argtypes = [_ip]
        dims = np.zeros(11, dtype=np.int64)
        info(_ptr(dims, _ip))
        want = [layout.ns, layout.n, layout.nc, layout.ng, layout.nd, layout.nout]
        if list(dims[:6]) != want:
            raise RuntimeError(f"compiled kernels of '{law}' have sizes {list(dims[:6])}, "
                               f"the layout says {want}")
        m = graph.m
        self.consts = np.ascontiguousarray(consts, dtype=np.float64).reshape(m, layout.nc)
        self.glob = np.ascontiguousarray(glob, dtype=np.float64)
        rowptr = np.ascontiguousarray(graph.rowptr, dtype=np.int64)
        col = np.ascontiguousarray(graph.col if graph.col.size else np.zeros(1, np.int64),
                                   dtype=np.int64)
        w = np.ascontiguousarray(graph.w if graph.w.size else np.zeros(1), dtype=np.float64)
        b = np.ascontiguousarray(graph.b if graph.b.size else np.zeros(1), dtype=np.float64)
        # the driver takes the constants as structure of arrays (nc x m)
        c = np.ascontiguousarray(self.consts.T) if self.consts.size else np.zeros(1)
        # keep every array the C side points to alive for the lifetime of the engine
        self._keep = [rowptr, col, w, b, c, self.glob]
        P = _Problem()
        P.m, P.dt = m, dt
        P.rowptr, P.col, P.w, P.b = _ptr(rowptr, _ip), _ptr(col, _ip), _ptr(w), _ptr(b)
        P.c, P.g = _ptr(c), _ptr(self.glob)
        P.threads = max(1, int(threads))
        self.P = P
        work = getattr(self.lib, kern["work"])
        work.restype = _int
        work.argtypes = [C.POINTER(_Problem)]
        self.work = np.zeros(int(work(C.byref(P))))
        self._run = getattr(self.lib, kern["run"])
        self._run.restype = C.c_int
        self._run.argtypes = [C.POINTER(_Problem), _int, _int, _dp, _dp, _dp, _dp, _dp, _dp,
                              _ip, _ip]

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
    """The same algorithm driven from Python, each stage one mapped interpreter call."""

    def __init__(self, artifact: Artifact, law: str, layout: Layout, graph: CSRGraph,
                 consts: np.ndarray, glob: np.ndarray, dt: float, threads: int = 1):
        stages = artifact.manifest["stages"][law]
        fns = load_functions(artifact, ["leader", *stages.values()])
        m = graph.m
        self.layout, self.m, self.dt = layout, m, dt
        self.leader = fns["leader"]
        self.f = {k: fns[v].map(m) for k, v in stages.items() if k != "gam"} if m else {}
        self.graph = graph
        self.C = np.asarray(consts, dtype=float).T.copy()       # nc x m
        self.g = np.asarray(glob, dtype=float)

    def _exchange(self, Z: np.ndarray, xd: np.ndarray) -> np.ndarray:
        # the interpreter works on n x m arrays
        return self.graph.exchange(Z.T, xd).T

    def _leader(self, sd, t):
        r = self.leader(sd, t, self.g)
        return (np.asarray(r[0]).ravel(), np.asarray(r[1]).ravel(), np.asarray(r[2]).ravel())

    def _stage(self, S, sd, t):
        kd, xd, xdd = self._leader(sd, t)
        if not self.m:
            return np.zeros_like(S), kd, xd, xdd, None
        n, m = self.layout.n, self.m
        zero = np.zeros((n, m))
        args = lambda E, ED: (S, E, ED, np.full((1, m), t), self.C, np.tile(self.g[:, None], (1, m)))
        Z = np.asarray(self.f["pre"](*args(zero, zero)))
        E = self._exchange(Z, xd)
        if not self.layout.dynamic:
            return np.asarray(self.f["mid"](*args(E, zero))), kd, xd, xdd, (E, zero)
        ZD = np.asarray(self.f["mid"](*args(E, zero)))
        ED = self._exchange(ZD, xdd)
        return np.asarray(self.f["post"](*args(E, ED))), kd, xd, xdd, (E, ED)

    def run(self, step0: int, nsteps: int, S: np.ndarray, sd: np.ndarray, out: np.ndarray,
            xd_out: np.ndarray, xd_dot_max: np.ndarray) -> RunResult:
        dt = self.dt
        X = S.T.copy()                    # ns x m
        y = sd.copy()
        for it in range(nsteps):
            t = (step0 + it) * dt
            th, t1 = t + 0.5 * dt, (step0 + it + 1) * dt
            K1, D1, _, xdd, _ = self._stage(X, y, t)
            np.maximum(xd_dot_max, np.abs(xdd), out=xd_dot_max)
            K2, D2, *_ = self._stage(X + 0.5 * dt * K1, y + 0.5 * dt * D1, th)
            K3, D3, *_ = self._stage(X + 0.5 * dt * K2, y + 0.5 * dt * D2, th)
            K4, D4, *_ = self._stage(X + dt * K3, y + dt * D3, t1)
            X = X + dt / 6 * (K1 + 2 * K2 + 2 * K3 + K4)
            y = y + dt / 6 * (D1 + 2 * D2 + 2 * D3 + D4)
            if not np.all(np.isfinite(X)):
                S[:] = X.T
                sd[:] = y
                bad = np.where(~np.all(np.isfinite(X), axis=0))[0]
                return RunResult(NONFINITE, step0 + it + 1, int(bad[0]) if bad.size else -1)
        S[:] = X.T
        sd[:] = y
        t = (step0 + nsteps) * dt
        _, _, xd, xdd, ee = self._stage(X, y, t)
        np.maximum(xd_dot_max, np.abs(xdd), out=xd_dot_max)
        xd_out[:self.layout.n], xd_out[self.layout.n:] = xd, xdd
        if self.m:
            E, ED = ee
            m = self.m
            o = self.f["out"](X, E, ED, np.full((1, m), t), self.C, np.tile(self.g[:, None], (1, m)))
            out[:] = np.asarray(o).T
        return RunResult(OK, -1, -1)


def make_engine(artifact: Artifact, *args, **kwargs):
    cls = CompiledEngine if artifact.backend == "compiled" else VMEngine
    return cls(artifact, *args, **kwargs)
