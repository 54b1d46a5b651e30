"""Build and load the hand-written C comparators (benchmarks/handc/*.c) through ctypes.

Variants of handc/kinematic.c (the kinematic law):
  scalar  cc -O3 -march=native                                  strict IEEE, one thread
  simd    cc -O3 -march=native -ffast-math -fno-builtin-cos -fopenmp-simd -DHANDC_SIMD
          (libmvec sin/cos; see the comment at the top of kinematic.c)
  omp     the simd flags + -fopenmp                               threads over agents
  scalar-recompute  scalar, recomputing sin/cos in the law loop (diagnostic)
Variants of handc/dynamic.c (the dynamic laws, one thread):
  ada-scalar, ada-simd   the adaptive law, with the scalar / simd flags above
  rob-scalar, rob-simd   the robust law (boundary layer), the same flags + -DHANDC_ROBUST
Variants of handc/car.c (the kinematic law of the car-like robot, n = 4, one thread):
  car-scalar, car-simd   with the scalar / simd flags above
"""

from __future__ import annotations

import ctypes as C
import hashlib
import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "handc" / "kinematic.c"
DYN_SOURCE = HERE / "handc" / "dynamic.c"
CAR_SOURCE = HERE / "handc" / "car.c"
BASE = ("-O3", "-march=native", "-fPIC", "-shared")
SIMD = ("-ffast-math", "-fno-builtin-cos", "-fopenmp-simd", "-DHANDC_SIMD")
VARIANTS = {
    "scalar": BASE,
    "simd": BASE + SIMD,
    "omp": BASE + ("-ffast-math", "-fno-builtin-cos", "-fopenmp", "-DHANDC_SIMD"),
    "scalar-recompute": BASE + ("-DHANDC_RECOMPUTE",),     # diagnostic only
    "ada-scalar": BASE,
    "ada-simd": BASE + SIMD,
    "rob-scalar": BASE + ("-DHANDC_ROBUST",),
    "rob-simd": BASE + SIMD + ("-DHANDC_ROBUST",),
    "car-scalar": BASE,
    "car-simd": BASE + SIMD,
}
SOURCES = {v: (DYN_SOURCE if v.startswith(("ada-", "rob-")) else
               CAR_SOURCE if v.startswith("car-") else SOURCE) for v in VARIANTS}
STEMS = {SOURCE: "kin", DYN_SOURCE: "dyn", CAR_SOURCE: "car"}

_idx = C.c_longlong
_dp = C.POINTER(C.c_double)
_ip = C.POINTER(_idx)


class Problem(C.Structure):
    _fields_ = [("m", _idx), ("dt", C.c_double), ("rowptr", _ip), ("col", _ip), ("w", _dp),
                ("b", _dp), ("eps", _dp), ("decay", C.c_double), ("floor", C.c_double),
                ("delta", C.c_double * 3), ("gamma3", C.c_double), ("p_amp", C.c_double),
                ("vd", C.c_double), ("w_amp", C.c_double), ("w_freq", C.c_double),
                ("threads", C.c_int)]


def cc() -> str:
    return os.environ.get("CC", "cc")


def compiler_version() -> str:
    try:
        out = subprocess.run([cc(), "--version"], capture_output=True, text=True, timeout=30)
        return (out.stdout.strip().splitlines() or ["unknown"])[0]
    except OSError:
        return "unknown"


def build(variant: str, outdir: Path) -> tuple[Path, float, list[str]]:
    """Compile one variant into outdir (reused when the source and flags are unchanged);
    returns (library, seconds spent compiling, command)."""
    flags = VARIANTS[variant]
    source = SOURCES[variant]
    src = source.read_bytes()
    tag = hashlib.sha256(src + " ".join(flags).encode() + compiler_version().encode())
    stem = STEMS[source]
    lib = outdir / f"lib{stem}_{variant}_{tag.hexdigest()[:10]}.so"
    cmd = [cc(), *flags, str(source), "-o", str(lib), "-lm"]
    if lib.is_file():
        return lib, 0.0, cmd
    outdir.mkdir(parents=True, exist_ok=True)
    tmp = lib.with_suffix(f".tmp{os.getpid()}")
    cmd_tmp = cmd[:-2] + [str(tmp), "-lm"]
    t0 = time.perf_counter()
    res = subprocess.run(cmd_tmp, capture_output=True, text=True)
    secs = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"compiling {source.name} ({variant}) failed:\n{res.stderr}")
    os.replace(tmp, lib)
    return lib, secs, cmd


def uses_libmvec(lib: Path) -> bool:
    """True when the library calls glibc's vector math (symbols _ZGV...)."""
    nm = shutil.which("nm")
    if nm is None:
        return False
    out = subprocess.run([nm, "-D", str(lib)], capture_output=True, text=True).stdout
    return "_ZGV" in out


class HandC:
    """One hand-C simulation: state in SoA arrays, run(step0, nsteps) advances in C."""

    def __init__(self, lib: Path, case, dt: float, threads: int = 1):
        self.lib = C.CDLL(os.fspath(lib))
        self.lib.kin_run.restype = C.c_int
        self.lib.kin_run.argtypes = [C.POINTER(Problem), _idx, _idx, _dp, _dp, _dp]
        self.lib.kin_work_size.restype = _idx
        self.lib.kin_work_size.argtypes = [_idx]
        m = case.m
        self._keep = [np.ascontiguousarray(a) for a in
                      (case.rowptr, case.col if case.col.size else np.zeros(1, np.int64),
                       case.w if case.w.size else np.zeros(1), case.b, case.eps)]
        rowptr, col, w, b, eps = self._keep
        P = Problem()
        P.m, P.dt = m, dt
        P.rowptr = rowptr.ctypes.data_as(_ip)
        P.col = col.ctypes.data_as(_ip)
        P.w, P.b, P.eps = (a.ctypes.data_as(_dp) for a in (w, b, eps))
        P.decay, P.floor = case.decay, case.floor
        for k in range(3):
            P.delta[k] = case.delta[k]
        P.gamma3, P.p_amp = case.gamma3, case.p_amp
        P.vd, P.w_amp, P.w_freq = case.vd, case.w_amp, case.w_freq
        P.threads = threads
        self.P = P
        self.m = m
        self.work = np.zeros(int(self.lib.kin_work_size(m)))
        self.S = np.ascontiguousarray(case.S0.T).copy()     # 4 x m (SoA)
        self.sd = np.array(case.sd0, dtype=float)

    def run(self, step0: int, nsteps: int) -> int:
        return self.lib.kin_run(C.byref(self.P), step0, nsteps,
                                self.S.ctypes.data_as(_dp), self.sd.ctypes.data_as(_dp),
                                self.work.ctypes.data_as(_dp))

    def state(self) -> np.ndarray:
        """m x 4 (X, Y, theta, beta), the layout of chainsym's kinematic state."""
        return self.S.T.copy()


class DynProblem(C.Structure):
    _fields_ = [("m", _idx), ("dt", C.c_double), ("rowptr", _ip), ("col", _ip), ("w", _dp),
                ("b", _dp), ("par", _dp), ("decay", C.c_double), ("floor", C.c_double),
                ("delta", C.c_double * 3), ("gamma3", C.c_double), ("p_amp", C.c_double),
                ("vd", C.c_double), ("w_amp", C.c_double), ("w_freq", C.c_double),
                ("phi", C.c_double)]


class DynHandC:
    """One hand-C simulation of a dynamic law (handc/dynamic.c): state in SoA arrays
    (chainsym's state order), run(step0, nsteps) advances in C; match() sets the initial
    velocities to T eta (initial_velocity: matched)."""

    def __init__(self, lib: Path, case, dt: float):
        self.lib = C.CDLL(os.fspath(lib))
        self.lib.dyn_run.restype = C.c_int
        self.lib.dyn_run.argtypes = [C.POINTER(DynProblem), _idx, _idx, _dp, _dp, _dp]
        self.lib.dyn_match.restype = None
        self.lib.dyn_match.argtypes = [C.POINTER(DynProblem), _idx, _dp, _dp, _dp]
        self.lib.dyn_work_size.restype = _idx
        self.lib.dyn_work_size.argtypes = [_idx]
        self.lib.dyn_ns.restype = C.c_int
        self.ns = int(self.lib.dyn_ns())
        m = case.m
        if case.S0.shape != (m, self.ns):
            raise ValueError(f"{lib.name} takes {self.ns} states per agent, the case has "
                             f"{case.S0.shape[1]}")
        self._keep = [np.ascontiguousarray(a) for a in
                      (case.rowptr, case.col if case.col.size else np.zeros(1, np.int64),
                       case.w if case.w.size else np.zeros(1), case.b,
                       np.ascontiguousarray(case.par.T))]
        rowptr, col, w, b, par = self._keep
        P = DynProblem()
        P.m, P.dt = m, dt
        P.rowptr = rowptr.ctypes.data_as(_ip)
        P.col = col.ctypes.data_as(_ip)
        P.w, P.b, P.par = (a.ctypes.data_as(_dp) for a in (w, b, par))
        P.decay, P.floor = case.decay, case.floor
        for k in range(3):
            P.delta[k] = case.delta[k]
        P.gamma3, P.p_amp = case.gamma3, case.p_amp
        P.vd, P.w_amp, P.w_freq = case.vd, case.w_amp, case.w_freq
        P.phi = case.phi
        self.P = P
        self.m = m
        self.work = np.zeros(int(self.lib.dyn_work_size(m)))
        self.S = np.ascontiguousarray(case.S0.T).copy()     # ns x m (SoA)
        self.sd = np.array(case.sd0, dtype=float)

    def match(self, step0: int = 0) -> None:
        self.lib.dyn_match(C.byref(self.P), step0, self.S.ctypes.data_as(_dp),
                           self.sd.ctypes.data_as(_dp), self.work.ctypes.data_as(_dp))

    def run(self, step0: int, nsteps: int) -> int:
        return self.lib.dyn_run(C.byref(self.P), step0, nsteps,
                                self.S.ctypes.data_as(_dp), self.sd.ctypes.data_as(_dp),
                                self.work.ctypes.data_as(_dp))

    def state(self) -> np.ndarray:
        """m x ns, the layout of chainsym's state of the law."""
        return self.S.T.copy()


class CarProblem(C.Structure):
    _fields_ = [("m", _idx), ("dt", C.c_double), ("rowptr", _ip), ("col", _ip), ("w", _dp),
                ("b", _dp), ("par", _dp), ("decay", C.c_double), ("floor", C.c_double),
                ("delta", C.c_double * 4), ("gamma", C.c_double * 4), ("vd", C.c_double),
                ("w_amp", C.c_double), ("l_d", C.c_double), ("th_max", C.c_double),
                ("ph_max", C.c_double)]


class CarHandC:
    """One hand-C simulation of the car-like robot's kinematic law (handc/car.c): state in
    SoA arrays (X, Y, theta, phi, beta1, beta2: chainsym's order), run(step0, nsteps)
    advances in C (status 2: an agent left model.domain)."""

    def __init__(self, lib: Path, case, dt: float):
        self.lib = C.CDLL(os.fspath(lib))
        self.lib.car_run.restype = C.c_int
        self.lib.car_run.argtypes = [C.POINTER(CarProblem), _idx, _idx, _dp, _dp, _dp]
        self.lib.car_work_size.restype = _idx
        self.lib.car_work_size.argtypes = [_idx]
        m = case.m
        self._keep = [np.ascontiguousarray(a) for a in
                      (case.rowptr, case.col if case.col.size else np.zeros(1, np.int64),
                       case.w if case.w.size else np.zeros(1), case.b,
                       np.ascontiguousarray(case.par.T))]
        rowptr, col, w, b, par = self._keep
        P = CarProblem()
        P.m, P.dt = m, dt
        P.rowptr = rowptr.ctypes.data_as(_ip)
        P.col = col.ctypes.data_as(_ip)
        P.w, P.b, P.par = (a.ctypes.data_as(_dp) for a in (w, b, par))
        P.decay, P.floor = case.decay, case.floor
        for k in range(4):
            P.delta[k] = case.delta[k]
            P.gamma[k] = case.gamma[k]
        P.vd, P.w_amp, P.l_d = case.vd, case.w_amp, case.l_d
        P.th_max, P.ph_max = case.th_max, case.ph_max
        self.P = P
        self.m = m
        self.work = np.zeros(int(self.lib.car_work_size(m)))
        self.S = np.ascontiguousarray(case.S0.T).copy()     # 6 x m (SoA)
        self.sd = np.array(case.sd0, dtype=float)

    def run(self, step0: int, nsteps: int) -> int:
        return self.lib.car_run(C.byref(self.P), step0, nsteps,
                                self.S.ctypes.data_as(_dp), self.sd.ctypes.data_as(_dp),
                                self.work.ctypes.data_as(_dp))

    def state(self) -> np.ndarray:
        """m x 6, the layout of chainsym's kinematic state (q, beta)."""
        return self.S.T.copy()
