"""Build and load the hand-written C baseline (benchmarks/handc/kinematic.c) through ctypes.

Variants (all from the same source):
  scalar  cc -O3 -march=native                                  strict IEEE, one thread
  simd    cc -O3 -march=native -ffast-math -fno-builtin-cos -fopenmp-simd -DHANDC_SIMD
          (libmvec sin/cos; see the comment at the top of kinematic.c)
  omp     the simd flags + -fopenmp                               threads over agents
  scalar-recompute  scalar, recomputing sin/cos in the law loop (diagnostic)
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
BASE = ("-O3", "-march=native", "-fPIC", "-shared")
VARIANTS = {
    "scalar": BASE,
    "simd": BASE + ("-ffast-math", "-fno-builtin-cos", "-fopenmp-simd", "-DHANDC_SIMD"),
    "omp": BASE + ("-ffast-math", "-fno-builtin-cos", "-fopenmp", "-DHANDC_SIMD"),
    "scalar-recompute": BASE + ("-DHANDC_RECOMPUTE",),     # diagnostic only
}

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
    src = SOURCE.read_bytes()
    tag = hashlib.sha256(src + " ".join(flags).encode() + compiler_version().encode())
    lib = outdir / f"libkin_{variant}_{tag.hexdigest()[:10]}.so"
    cmd = [cc(), *flags, str(SOURCE), "-o", str(lib), "-lm"]
    if lib.is_file():
        return lib, 0.0, cmd
    outdir.mkdir(parents=True, exist_ok=True)
    tmp = lib.with_suffix(f".tmp{os.getpid()}")
    cmd_tmp = cmd[:-2] + [str(tmp), "-lm"]
    t0 = time.perf_counter()
    res = subprocess.run(cmd_tmp, capture_output=True, text=True)
    secs = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"compiling {SOURCE.name} ({variant}) failed:\n{res.stderr}")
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
