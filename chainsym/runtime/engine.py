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

from ..artifacts.backends import COMPILED, Damaged, backend
from ..artifacts.cache import Artifact
from ..artifacts.names import LIB
from ..artifacts.verify import brief, elf_problem
from ..codegen import abi
from ..codegen.layout import Layout
from ..errors import BuildError
from .exchange import NetSetup
from .graph import CSRGraph

OK, NONFINITE = abi.STATUS["OK"], abi.STATUS["NONFINITE"]   # run's status codes
OUTSIDE = abi.STATUS["OUTSIDE"]                              # left model.domain

_int = C.c_longlong
_dp = C.POINTER(C.c_double)
_ip = C.POINTER(_int)
_Problem = abi.ctypes_problem()
_Net = abi.ctypes_net()


@dataclass
class RunResult:
    status: int
    bad_step: int
    bad_agent: int


class Switching:
    """The schedule's graph switches, shared by both engines:
    ``run`` cuts its steps where the graph in force changes (``_run_piece`` runs one piece
    over one graph) and, when the steps end where a new graph comes into force, evaluates
    the outputs again with it (they are what stage 0 of that step hears)."""

    net: NetSetup | None = None

    def _use_graph(self, g: int) -> None:
        raise NotImplementedError

    def _run_piece(self, step0, nsteps, S, sd, out, xd_out, xd_dot_max) -> RunResult:
        raise NotImplementedError

    @property
    def lost(self) -> int:
        return 0

    def run(self, step0: int, nsteps: int, S: np.ndarray, sd: np.ndarray, out: np.ndarray,
            xd_out: np.ndarray, xd_dot_max: np.ndarray) -> RunResult:
        net = self.net
        if net is None or (len(net.starts) == 1 and not net.exchanges):
            return self._run_piece(step0, nsteps, S, sd, out, xd_out, xd_dot_max)
        res = RunResult(OK, -1, -1)
        g = net.graph_at(step0)
        for s, n, g in net.segments(step0, nsteps):
            self._use_graph(g)
            res = self._run_piece(s, n, S, sd, out, xd_out, xd_dot_max)
            if res.status != OK:
                return res
        end = net.graph_at(step0 + nsteps)
        if end != g or nsteps == 0:
            self._use_graph(end)
            res = self._run_piece(step0 + nsteps, 0, S, sd, out, xd_out, xd_dot_max)
        return res


def _ptr(a: np.ndarray, kind=_dp):
    return a.ctypes.data_as(kind)


def damaged(artifact: Artifact, what: str) -> BuildError:
    """The error for a cache entry whose artifact does not load."""
    vm = "" if artifact.backend == COMPILED.name else f" --backend {artifact.backend}"
    return BuildError(f"the cache entry {artifact.path} is damaged: {what}",
                      f"rebuild it with chainsym generate SPEC --force{vm} (SPEC being the "
                      f"spec named {artifact.manifest.spec_name!r})")


def load_functions(artifact: Artifact, names=None) -> dict:
    """The emitted functions (all, or those in ``names``) as CasADi Functions, loaded the
    artifact's backend's way (artifacts.backends); BuildError for a damaged entry."""
    man = artifact.manifest
    wanted = set(man.functions if names is None else names)
    try:
        return backend(artifact.backend).functions(artifact.path, man, wanted)
    except Damaged as exc:
        raise damaged(artifact, str(exc)) from exc


class CompiledEngine(Switching):
    """The law's compiled run function (codegen/c/driver.c with the law's kernels)."""

    #: model.domain is compiled into the kernels (abi.c_domain): the engine is not given it
    tests_domain = False

    def __init__(self, artifact: Artifact, law: str, layout: Layout, graph: CSRGraph,
                 consts: np.ndarray, glob: np.ndarray, dt: float, threads: int = 1,
                 network: NetSetup | None = None):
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
        # the driver takes the constants as structure of arrays (nc x m)
        c = np.ascontiguousarray(consts.T) if consts.size else np.zeros(1)
        # keep every array the C side points to alive for the lifetime of the engine
        self._keep = [c, self.glob]
        P = _Problem()
        P.m, P.dt = m, dt
        P.c, P.g = _ptr(c), _ptr(self.glob)
        P.threads = max(1, int(threads))
        self.P = P
        self.net = network
        self._netc = None
        made: dict[int, tuple] = {}         # a schedule's repeated graphs share their arrays
        for G in (network.graphs if network is not None else (graph,)):
            if id(G) not in made:
                made[id(G)] = self._graph_arrays(G)
        self._graphs = [made[id(G)] for G in
                        (network.graphs if network is not None else (graph,))]
        self._use_graph(0)
        if network is not None and network.exchanges:
            self._set_up_net(network, layout, m)
        work.restype = _int
        work.argtypes = [C.POINTER(_Problem)]
        self.work = np.zeros(int(work(C.byref(P))))
        self._run = run
        self._run.restype = C.c_int
        self._run.argtypes = abi.run_argtypes(_Problem)

    @staticmethod
    def _graph_arrays(G: CSRGraph) -> tuple:
        """A graph's CSR arrays as the driver reads them (never empty) and their pointers."""
        rowptr = np.ascontiguousarray(G.rowptr, dtype=np.int64)
        col = np.ascontiguousarray(G.col if G.col.size else np.zeros(1, np.int64),
                                   dtype=np.int64)
        w = np.ascontiguousarray(G.w if G.w.size else np.zeros(1), dtype=np.float64)
        b = np.ascontiguousarray(G.b if G.b.size else np.zeros(1), dtype=np.float64)
        return (rowptr, col, w, b), (_ptr(rowptr, _ip), _ptr(col, _ip), _ptr(w), _ptr(b))

    def _use_graph(self, g: int) -> None:
        P = self.P
        _, (P.rowptr, P.col, P.w, P.b) = self._graphs[g]
        if self._netc is not None:
            self._netc.reset_step = self.net.starts[g]

    def _set_up_net(self, net: NetSetup, L: Layout, m: int) -> None:
        """The network struct and its buffers (docs/math.md, section 13)."""
        nv = 2 * L.n if L.dynamic else L.n
        D = net.delay
        self._netbuf = [np.zeros((D + 1) * 4 * nv * m if D > 0 else 1),
                        np.zeros((D + 1) * 4 * 2 * L.n if D > 0 else 1),
                        np.zeros(max(1, net.max_links * nv)), np.zeros(max(1, m * nv)),
                        np.ones(max(1, net.max_links), dtype=np.uint8)]
        hist, lhist, held, lheld, dlv = self._netbuf
        N = _Net()
        N.delay, N.loss, N.noise, N.seed = D, net.loss, net.noise, net.seed
        N.reset_step = net.starts[0]
        N.hist, N.lhist, N.held, N.lheld = _ptr(hist), _ptr(lhist), _ptr(held), _ptr(lheld)
        N.dlv = dlv.ctypes.data_as(C.POINTER(C.c_ubyte))
        N.lost = 0
        self._netc = N
        self.P.net = C.pointer(N)

    @property
    def lost(self) -> int:
        return int(self._netc.lost) if self._netc is not None else 0

    def _run_piece(self, step0: int, nsteps: int, S: np.ndarray, sd: np.ndarray,
                   out: np.ndarray, xd_out: np.ndarray, xd_dot_max: np.ndarray) -> RunResult:
        for a in (S, sd, out, xd_out, xd_dot_max):
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError("engine arrays must be C-contiguous float64")
        bs, ba = _int(-1), _int(-1)
        status = self._run(C.byref(self.P), step0, nsteps, _ptr(S), _ptr(sd), _ptr(self.work),
                           _ptr(out), _ptr(xd_out), _ptr(xd_dot_max), C.byref(bs),
                           C.byref(ba))
        return RunResult(int(status), int(bs.value), int(ba.value))
