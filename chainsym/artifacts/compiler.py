"""The system C compiler: discovery, flags, a captured compile.

Every compiler command has a time limit: CHAINSYM_CC_TIMEOUT seconds when that is set,
else TIMEOUT_BASE_S plus TIMEOUT_PER_KB_S per kilobyte of the source it compiles (or of the
objects it links). A command that runs over it is stopped with everything it started.
"""

from __future__ import annotations

import functools
import os
import re
import shlex
import shutil
import signal
import subprocess
import tempfile
import threading
from dataclasses import dataclass

from ..errors import BuildError
from ..tools import kill_group

STRICT_FLAGS = ("-O3", "-march=native", "-fno-semantic-interposition", "-fPIC")
# -ffast-math lets gcc call glibc's vector libm (libmvec) in the agent loops; without
# -fno-builtin-cos it fuses sin and cos of one angle into sincos, which has no vector form
FAST_FLAGS = STRICT_FLAGS + ("-ffast-math", "-fno-builtin-cos")
WARN_FLAGS = ("-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter")
TIMEOUT_ENV = "CHAINSYM_CC_TIMEOUT"
TIMEOUT_BASE_S = 120.0
TIMEOUT_PER_KB_S = 0.1


@dataclass(frozen=True)
class Compiler:
    path: str
    version: str
    target: str        # what -march=native resolves to: part of the cache key
    openmp: bool


def compiler_command() -> str:
    return os.environ.get("CC", "cc")


@functools.lru_cache(maxsize=4)
def find_compiler(cc: str | None = None) -> Compiler:
    cc = cc or compiler_command()
    path = shutil.which(cc)
    if path is None:
        raise BuildError(f"no C compiler found (looked for '{cc}')",
                         "install gcc (apt-get install gcc) or set CC; or use --backend vm")
    try:
        res = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise BuildError(f"the C compiler '{path}' does not run: {exc}",
                         "check the compiler installation, or use --backend vm") from exc
    if res.returncode != 0:
        raise BuildError(f"'{path} --version' failed", "check CC, or use --backend vm",
                         command=f"{path} --version", log_tail=_tail(res.stderr))
    version = (res.stdout.strip().splitlines() or ["unknown"])[0]
    target = _native_target(path)
    return Compiler(path, version, target, _has_openmp(path))


def _native_target(path: str) -> str:
    try:
        res = subprocess.run([path, "-march=native", "-E", "-v", "-x", "c", os.devnull],
                             capture_output=True, text=True, timeout=30)
        # gcc echoes the option as given ('-march=native') before the resolved one on the
        # cc1 line (-march=cooperlake); clang gives the resolved CPU as -target-cpu
        names = [m for m in re.findall(r"-march=([\w.+-]+)", res.stderr) if m != "native"]
        names += re.findall(r'"?-target-cpu"? "?([\w.+-]+)', res.stderr)
        return names[0] if names else "unknown"
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def _has_openmp(path: str) -> bool:
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "omp.c")
        with open(src, "w") as fh:
            fh.write("#include <omp.h>\nint f(void){return omp_get_max_threads();}\n")
        try:
            res = subprocess.run([path, "-fopenmp", "-fPIC", "-shared", src, "-o",
                                  os.path.join(tmp, "omp.so")], capture_output=True, timeout=60)
        except (OSError, subprocess.TimeoutExpired):
            return False
        return res.returncode == 0 and os.path.isfile(os.path.join(tmp, "omp.so"))


def vector_libm(comp: Compiler) -> str | None:
    """The vector sin the compiler calls for an `omp simd` loop under FAST_FLAGS (e.g.
    _ZGVdN4v_sin: --fast-math builds vectorise across agents), or None."""
    src = ("#include <math.h>\nvoid f(const double *restrict x, double *restrict y, int n) {\n"
           "#pragma omp simd\n  for (int i = 0; i < n; ++i) y[i] = sin(x[i]);\n}\n")
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "v.c")
        with open(path, "w") as fh:
            fh.write(src)
        omp = ["-fopenmp"] if comp.openmp else ["-fopenmp-simd"]
        try:
            res = subprocess.run([comp.path, *FAST_FLAGS, *omp, "-S", path, "-o", "-"],
                                 capture_output=True, text=True, timeout=60)
        except (OSError, subprocess.TimeoutExpired):
            return None
    found = re.findall(r"_ZGV\w*sin\w*", res.stdout) if res.returncode == 0 else []
    return sorted(set(found))[0] if found else None


def _first_error(text: str) -> str:
    """': <the first line that mentions an error>' (or the last line) of compiler output."""
    lines = [ln.strip() for ln in text.strip().splitlines() if ln.strip()]
    if not lines:
        return ""
    line = next((ln for ln in lines if "error" in ln.lower()), lines[-1])
    return ": " + (line if len(line) <= 200 else line[:197] + "...")


def _tail(text: str, lines: int = 20) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


def timeout_for(inputs: list[str], cwd: str | None = None) -> float:
    """Seconds one compiler command may take: $CHAINSYM_CC_TIMEOUT, or the base plus the
    per-kilobyte allowance for ``inputs``."""
    text = os.environ.get(TIMEOUT_ENV, "").strip()
    if text:
        try:
            value = float(text)
        except ValueError:
            value = 0.0
        if not value > 0 or value == float("inf"):
            raise BuildError(f"{TIMEOUT_ENV} must be a positive number of seconds, got "
                             f"'{text[:40]}'", f"set e.g. {TIMEOUT_ENV}=600, or unset it")
        return value
    size = 0
    for name in inputs:
        try:
            size += os.path.getsize(os.path.join(cwd or ".", name))
        except OSError:
            pass
    return TIMEOUT_BASE_S + TIMEOUT_PER_KB_S * size / 1024


class _Jobs:
    """The compiler processes of one compile_shared call, each in its own process group,
    so that a timeout, a failure elsewhere or an interruption stops them and everything
    they started."""

    def __init__(self):
        self.lock = threading.Lock()
        self.procs: set[subprocess.Popen] = set()
        self.stopped = False

    def start(self, cmd, cwd):
        with self.lock:
            if self.stopped:
                return None
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, cwd=cwd, start_new_session=True)
            self.procs.add(proc)
            return proc

    def done(self, proc):
        with self.lock:
            self.procs.discard(proc)

    def stop(self):
        with self.lock:
            self.stopped = True
            procs = list(self.procs)
        for proc in procs:
            kill_group(proc)


def _signal_name(code: int) -> str:
    try:
        name = signal.Signals(-code).name
    except ValueError:
        return f"signal {-code}"
    return name + (" (file size limit)" if name == "SIGXFSZ" else "")


def _run(cmd: list[str], cwd: str | None, output: str, inputs: list[str],
         jobs: _Jobs | None = None) -> None:
    """Run one compiler command that must write ``output``."""
    what = " ".join(inputs) if len(inputs) <= 2 else f"{len(inputs)} objects into {output}"
    seconds = timeout_for(inputs, cwd)
    jobs = jobs or _Jobs()
    try:
        proc = jobs.start(cmd, cwd)
    except OSError as exc:
        raise BuildError(f"the C compiler '{cmd[0]}' does not run: {exc.strerror or exc}",
                         "check CC and the compiler installation, or use --backend vm",
                         command=shlex.join(cmd), source_dir=cwd) from exc
    if proc is None:
        return                            # stopped: another command failed first
    try:
        out, err = proc.communicate(timeout=seconds)
    except subprocess.TimeoutExpired as exc:
        kill_group(proc)
        proc.communicate()
        raise BuildError(f"the C compiler did not finish {what} within {seconds:g} s "
                         "(stopped)",
                         f"set {TIMEOUT_ENV} to more seconds (e.g. {TIMEOUT_ENV}="
                         f"{max(600, int(seconds * 4))}), or check CC",
                         command=shlex.join(cmd), source_dir=cwd) from exc
    except BaseException:
        kill_group(proc)
        raise
    finally:
        jobs.done(proc)
    if jobs.stopped and proc.returncode != 0:
        return                            # killed because another command failed first
    if proc.returncode != 0:
        why = f"exit {proc.returncode}" if proc.returncode > 0 else \
            f"killed by {_signal_name(proc.returncode)}"
        if "no space left on device" in (err + out).lower():
            raise BuildError(f"the disk is full: the C compiler could not write compiling "
                             f"{what} ({why})", "free some space, or set CHAINSYM_GENERATED "
                             "to a folder on a disk with room",
                             command=shlex.join(cmd), log_tail=_tail(err + out))
        if "file size limit exceeded" in (err + out).lower():
            raise BuildError(f"the C compiler was stopped by the file size limit compiling "
                             f"{what} ({why})",
                             "raise the file size limit (ulimit -f unlimited)",
                             command=shlex.join(cmd), log_tail=_tail(err + out),
                             source_dir=cwd)
        raise BuildError(f"compiling the generated C failed ({why})" + _first_error(err + out),
                         "check CC and the compiler installation, or use --backend vm; "
                         "report it with the kept source",
                         command=shlex.join(cmd), log_tail=_tail(err + out),
                         source_dir=cwd)
    if not os.path.isfile(os.path.join(cwd or ".", output)):
        raise BuildError(f"the C compiler exited 0 without writing {output} (compiling {what})",
                         "check CC and the compiler installation, or use --backend vm",
                         command=shlex.join(cmd), log_tail=_tail(err + out), source_dir=cwd)


def compile_shared(comp: Compiler, sources: list[str], output: str, flags: tuple[str, ...],
                   cwd: str | None = None) -> float:
    """Compile ``sources`` into the shared library ``output``; returns seconds. Each source
    is compiled to an object file, as many at a time as there are usable cores, then
    linked. A failure raises BuildError with the command, the log tail and the kept
    source folder, and stops the other compiler commands still running."""
    import time
    from concurrent.futures import ThreadPoolExecutor
    omp = ("-fopenmp",) if comp.openmp else ()
    t0 = time.perf_counter()
    objs = [os.path.splitext(src)[0] + ".o" for src in sources]
    cmds = [[comp.path, *flags, *omp, "-c", src, "-o", obj] for src, obj in zip(sources, objs)]
    jobs = _Jobs()
    workers = max(1, min(len(cmds), len(os.sched_getaffinity(0))))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(_run, cmd, cwd, obj, [src], jobs)
                for cmd, src, obj in zip(cmds, sources, objs)]
        try:
            for fut in futs:
                fut.result()              # the first failure, in source order
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            jobs.stop()
            raise
    _run([comp.path, *flags, *omp, "-shared", *objs, "-o", output, "-lm"], cwd, output, objs)
    for obj in objs:
        try:
            os.remove(os.path.join(cwd or ".", obj))
        except OSError:
            pass
    return time.perf_counter() - t0
