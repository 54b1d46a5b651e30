"""Hash-keyed artifacts: ``generated/<spec-name>/<hash12>/``.

The key hashes what the generated code depends on (the model and controller structure, not
the team, graph or initial states), the versions of chainsym, SymPy and CasADi, the compiler,
its resolved target and flags, and the backend. A build happens in a temporary folder that is
renamed into place only after it has been loaded and checked; a file lock serialises
concurrent builds of one key; an entry whose manifest or checksums do not match, or whose
artifact no longer loads, is rebuilt, never trusted.

A cache root chainsym writes to is marked with a standard ``CACHEDIR.TAG``; ``prune`` works
only in a root so marked and removes only what it can prove chainsym wrote: spec-named
folders holding key-named entries, build leftovers and locks, never following a symbolic
link.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import json
import os
import re
import resource
import shutil
import stat
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import sys
from importlib.metadata import version as _dist_version

from .. import __version__
from ..errors import BuildError, OutputError
from ..model.spec import Spec
from ..model.vocabulary import LAW_TAGS
from .compiler import FAST_FLAGS, STRICT_FLAGS, Compiler, compile_shared, find_compiler

MANIFEST_FORMAT = "chainsym-manifest/1"
C_SOURCES = Path(__file__).resolve().parent.parent / "codegen" / "c"
DRIVER = C_SOURCES / "driver.c"
KERNEL_COMMON = C_SOURCES / "kernel_common.h"
GEN_C = "chainsym_gen.c"
LIB = "libchainsym.so"
VM_FILE = "functions.casadi"
TAG = "CACHEDIR.TAG"
TAG_SIGNATURE = "Signature: 8a477f597d28d172789f06886806bc55"
TAG_TEXT = (TAG_SIGNATURE + "\n# This file is a cache directory tag created by chainsym: this "
            "folder holds chainsym's build cache (chainsym generate, chainsym prune).\n")
SPEC_DIR_RE = re.compile(r"[a-z0-9_-]{1,64}")
KEY_RE = re.compile(r"[0-9a-f]{12}")
TMP_RE = re.compile(r"\.tmp-([0-9a-f]{12})-[0-9]+-[0-9a-f]{6}")
OLD_RE = re.compile(r"\.old-([0-9a-f]{12})-[0-9a-f]{6}")
LOCK_RE = re.compile(r"\.lock-([0-9a-f]{12})")
#: the file names chainsym writes into an entry (or its temporary build folder)
_SOURCES = {GEN_C, GEN_C.replace(".c", ".h"), "driver.c", KERNEL_COMMON.name,
            *(f"kernel_{tag}.c" for tag in LAW_TAGS.values())}
OWN_FILES = frozenset(_SOURCES | {LIB, VM_FILE, "manifest.json", "manifest.json.part"}
                      | {n[:-2] + ".o" for n in _SOURCES if n.endswith(".c")})


@dataclass(frozen=True)
class Artifact:
    path: Path
    manifest: dict
    hit: bool
    note: str | None = None        # e.g. why a cached entry was rebuilt

    @property
    def backend(self) -> str:
        return self.manifest["backend"]

    @property
    def library(self) -> Path:
        return self.path / LIB


def default_root() -> Path:
    """$CHAINSYM_GENERATED, or generated/ when it is unset or empty."""
    return Path(os.environ.get("CHAINSYM_GENERATED") or "generated")


def brief(exc: BaseException) -> str:
    """One informative line of an exception's message (CasADi's start with an assertion
    location line, then the reason)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    lines = [ln for ln in lines if not re.search(r"Assertion .* failed:?$", ln)] or lines
    line = lines[0] if lines else type(exc).__name__
    return line if len(line) <= 200 else line[:197] + "..."


def import_casadi():
    """The casadi module, or a one-line BuildError when it cannot be imported (not
    installed, broken, or shadowed by another folder named casadi)."""
    try:
        import casadi
        return casadi
    except Exception as exc:            # a broken install raises anything from its __init__
        where = ""
        try:
            import importlib.util
            spec = importlib.util.find_spec("casadi")
            if spec is not None and spec.origin:
                where = f" (found at {Path(spec.origin).parent})"
        except Exception:
            pass
        raise BuildError(f"CasADi cannot be imported{where}: {type(exc).__name__}: {brief(exc)}",
                         "reinstall it (pip install --force-reinstall casadi), or remove the "
                         "folder named casadi that shadows it on PYTHONPATH") from exc


def _sha(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _lib_version(name: str) -> str:
    """A library's version without importing it (a cache hit need not load CasADi)."""
    mod = sys.modules.get(name)
    return getattr(mod, "__version__", None) or _dist_version(name)


#: the subpackages whose code shapes an artifact: the spec records and the spec reader, the
#: derivation, the code generator (driver and kernel sources included) and the build
SHAPING_PACKAGES = ("model", "specfile", "derivation", "codegen", "artifacts")


def code_fingerprint(pkg: Path | None = None) -> str:
    """Hash of every shipped source (.py, .c, .h) of chainsym's packages that shape an
    artifact, by relative path and content."""
    pkg = Path(__file__).resolve().parent.parent if pkg is None else Path(pkg)
    h = hashlib.sha256()
    for sub in SHAPING_PACKAGES:
        files = sorted(f for f in (pkg / sub).rglob("*")
                       if f.suffix in (".py", ".c", ".h") and f.is_file()
                       and "__pycache__" not in f.parts)
        for f in files:
            data = f.read_bytes()
            h.update(f"{f.relative_to(pkg).as_posix()}\0{len(data)}\0".encode())
            h.update(data)
    return h.hexdigest()


def _versions() -> dict[str, str]:
    return {"chainsym": __version__, "sympy": _lib_version("sympy"),
            "casadi": _lib_version("casadi")}


def builder() -> str:
    """What the current chainsym installation puts into every key besides the spec and the
    compiler: its version, SymPy's and CasADi's, and its own code. An entry with another
    builder can never be hit again (see prune)."""
    payload = {**_versions(), "code": code_fingerprint()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def cache_key(spec: Spec, backend: str, comp: Compiler | None, flags: tuple[str, ...]) -> str:
    payload = {"model": spec.model_hash(), "backend": backend, "builder": builder()}
    if backend == "compiled" and comp is not None:
        payload.update(compiler=comp.version, target=comp.target, flags=list(flags),
                       openmp=comp.openmp)
    text = json.dumps(payload, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def _manifest_digest(manifest: dict) -> str:
    """SHA-256 of the manifest's canonical JSON without its own digest field."""
    body = {k: v for k, v in manifest.items() if k != "manifest_sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _is_regular(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def _is_real_dir(path: Path) -> bool:
    """A folder, not a symbolic link to one."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode)
    except OSError:
        return False


def _read_manifest(path: Path) -> dict | None:
    """The entry's manifest when it is a regular file holding a manifest whose digest
    matches, else None."""
    mf = path / "manifest.json"
    if not _is_real_dir(path) or not _is_regular(mf):
        return None
    try:
        manifest = json.loads(mf.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) \
            or manifest.get("manifest_sha256") != _manifest_digest(manifest):
        return None                       # edited, or not a manifest at all
    return manifest


def _checksums_match(path: Path, manifest: dict) -> bool:
    artifacts = manifest.get("artifacts")
    if not isinstance(artifacts, dict):
        return False
    for name, digest in artifacts.items():
        f = path / name
        if not _is_regular(f):
            return False
        try:
            if _sha(f) != digest:
                return False
        except OSError:
            return False
    return True


def validate(path: Path, key: str) -> dict | None:
    """The manifest when the entry at ``path`` is a real folder (not a symbolic link),
    complete and untampered, else None."""
    manifest = _read_manifest(path)
    if manifest is None:
        return None
    if manifest.get("format") != MANIFEST_FORMAT or manifest.get("key") != key:
        return None
    return manifest if _checksums_match(path, manifest) else None


def elf_problem(lib: Path) -> str | None:
    """What makes ``lib`` unsafe to load, checked without loading it: not an ELF file, or
    a header, program header or segment beyond the end of the file (a truncated library
    would crash the process that maps it). None when it looks whole."""
    import struct
    try:
        size = os.stat(lib).st_size
        with open(lib, "rb") as fh:
            head = fh.read(64)
            if head[:4] != b"\x7fELF":
                return "not a shared library (no ELF header)"
            if len(head) < 6 or (head[4] == 2 and len(head) < 64):
                return "truncated (its header is incomplete)"
            if head[4] != 2 or head[5] != 1:
                return None               # not 64-bit little-endian: left to the loader
            phoff, shoff = struct.unpack_from("<QQ", head, 0x20)
            phentsize, phnum, shentsize, shnum = struct.unpack_from("<HHHH", head, 0x36)
            if phoff + phnum * phentsize > size or shoff + shnum * shentsize > size:
                return f"truncated ({size} bytes: its headers lie beyond the end)"
            fh.seek(phoff)
            table = fh.read(phnum * phentsize)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    except struct.error:
        return "truncated (its header is incomplete)"
    for i in range(phnum):
        p_type, = struct.unpack_from("<I", table, i * phentsize)
        p_offset, = struct.unpack_from("<Q", table, i * phentsize + 8)
        p_filesz, = struct.unpack_from("<Q", table, i * phentsize + 32)
        if p_type == 1 and p_offset + p_filesz > size:          # PT_LOAD
            return f"truncated ({size} bytes: a segment ends at byte {p_offset + p_filesz})"
    return None


def verify(path: Path, manifest: dict, external: bool = True) -> str | None:
    """Load the entry's artifact and compare it with its manifest; None when it loads and
    matches, else what is wrong (naming the file). A compiled library is loaded with
    ctypes, every law's ``_info`` sizes are compared with the manifest's layouts, every
    emitted function's symbols must be present and, with ``external``, each function is
    loaded through casadi.external. A serialised one is deserialised: the functions, their
    order, names and numbers of inputs and outputs must match."""
    from ..codegen import abi
    try:
        if manifest["backend"] == "compiled":
            lib = path / LIB
            problem = elf_problem(lib)
            if problem:
                return f"{lib} does not load: {problem}"
            try:
                handle = ctypes.CDLL(os.fspath(lib))
            except OSError as exc:
                return f"{lib} does not load: {brief(exc).replace(f'{lib}: ', '')}"
            for law, kern in manifest["kernels"].items():
                for sym in (kern["run"], kern["work"], kern["info"]):
                    if not hasattr(handle, sym):
                        return f"{lib} lacks the symbol {sym}"
                problem = abi.info_problem(handle, law, manifest["layouts"][law], kern)
                if problem:
                    return f"{lib}: {problem}"
            for name, info in manifest["functions"].items():
                for sym in (info["symbol"], info["symbol"] + "_n_in", info["symbol"] + "_n_out"):
                    if not hasattr(handle, sym):
                        return f"{lib} lacks the symbol {sym}"
            if external:
                ca = import_casadi()
                for name, info in manifest["functions"].items():
                    try:
                        f = ca.external(info["symbol"], os.fspath(lib))
                    except RuntimeError as exc:
                        return f"{lib}: function {name} does not load: {brief(exc)}"
                    problem = _compare(f, name, info)
                    if problem:
                        return f"{lib}: {problem}"
            return None
        ca = import_casadi()
        vm = path / VM_FILE
        try:
            de = ca.FileDeserializer(os.fspath(vm))
            for name in manifest["function_order"]:
                f = de.unpack()
                problem = _compare(f, name, manifest["functions"][name])
                if problem:
                    return f"{vm}: {problem}"
        except RuntimeError as exc:
            return f"{vm} does not deserialise: {brief(exc)}"
        try:
            de.unpack()
        except RuntimeError:
            return None                   # the end of the file, as expected
        return f"{vm} holds more functions than the manifest lists"
    except (KeyError, TypeError, ValueError) as exc:
        return f"{path / 'manifest.json'} does not describe the artifact ({type(exc).__name__}: " \
               f"{brief(exc)})"


def _compare(f, name: str, info: dict) -> str | None:
    if f.name() != info["symbol"]:
        return f"function {name} is named {f.name()}, the manifest says {info['symbol']}"
    if f.n_in() != len(info["inputs"]) or f.n_out() != len(info["outputs"]):
        return (f"function {name} has {f.n_in()} inputs and {f.n_out()} outputs, the "
                f"manifest says {len(info['inputs'])} and {len(info['outputs'])}")
    return None


# ---- file-system faults -----------------------------------------------------------------
def _blocker(path: Path) -> Path | None:
    """The nearest existing ancestor-or-self of ``path`` that is not a folder."""
    for p in (path, *path.parents):
        try:
            st = os.stat(p)
        except OSError:
            continue
        return None if stat.S_ISDIR(st.st_mode) else p
    return None


def _fs_fault(exc: OSError, root: Path, path: Path | None = None) -> str:
    """One line for a failing write under the cache root."""
    where = Path(exc.filename) if getattr(exc, "filename", None) else (path or root)
    code = exc.errno
    if code in (errno.ENOTDIR, errno.EEXIST):
        b = _blocker(where) or _blocker(root)
        if b is not None:
            return f"{b} is a file, not a folder"
    if code == errno.EROFS:
        return f"cache root {root} is not writable (read-only file system)"
    if code in (errno.EACCES, errno.EPERM):
        return f"cache root {root} is not writable (permission denied: {where})"
    if code in (errno.ENOSPC, errno.EDQUOT):
        return f"no space left on device while writing {where}"
    if code == errno.EFBIG:
        return f"file size limit reached while writing {where}"
    return f"cannot write {where}: {exc.strerror or exc}"


def _fs_build_error(exc: OSError, root: Path, path: Path | None = None) -> BuildError:
    text = _fs_fault(exc, root, path)
    if "file size limit" in text:
        fix = "raise the file size limit (ulimit -f unlimited), or set CHAINSYM_GENERATED"
    elif "is a file" in text:
        fix = "set CHAINSYM_GENERATED to a folder (or unset it for generated/)"
    else:
        fix = "set CHAINSYM_GENERATED to a writable folder with free space"
    return BuildError(text, fix)


def _write_limit(tmp: Path) -> BuildError | None:
    """A BuildError when a file of the build reached the file size limit or the disk is
    full: CasADi's code generator and serialiser do not report failing writes, so a
    truncated file is recognised by its size."""
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    try:
        files = [f for f in tmp.iterdir() if _is_regular(f)]
        if soft != resource.RLIM_INFINITY:
            for f in files:
                if os.lstat(f).st_size >= soft:
                    return BuildError(f"file size limit reached while writing {f} "
                                      f"({soft} bytes)",
                                      "raise the file size limit (ulimit -f unlimited)")
        vfs = os.statvfs(tmp)
        if vfs.f_bavail == 0:
            return BuildError(f"no space left on device while writing {tmp}",
                              "free some space, or set CHAINSYM_GENERATED to another folder")
    except OSError:
        pass
    return None


# ---- the cache root's tag and the lock --------------------------------------------------
def is_tagged(root: Path) -> bool:
    """True when ``root`` holds a CACHEDIR.TAG written by chainsym."""
    tag = Path(root) / TAG
    if not _is_regular(tag):
        return False
    try:
        with open(tag, "rb") as fh:
            head = fh.read(4096).decode("utf-8", "replace")
    except OSError:
        return False
    return head.startswith(TAG_SIGNATURE) and "created by chainsym" in head


def tag_root(root: Path) -> None:
    """Mark ``root`` as chainsym's cache root (a CACHEDIR.TAG, which backup tools also
    honour); an existing CACHEDIR.TAG is left as it is."""
    tag = Path(root) / TAG
    if os.path.lexists(tag):
        return
    part = Path(root) / f".{TAG}.{os.getpid()}-{uuid.uuid4().hex[:6]}"
    try:
        with open(part, "x") as fh:
            fh.write(TAG_TEXT)
        os.replace(part, tag)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(part)
        raise


@contextlib.contextmanager
def _locked(lock_path: Path):
    """Hold the build lock of one key. The holder removes the lock file before releasing
    it, so none is left behind; a process that acquires a lock file that is no longer the
    one at its path (its holder removed it meanwhile) opens the new one and tries again."""
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
    while True:
        fd = os.open(lock_path, flags, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            mine = os.fstat(fd)
            try:
                now = os.lstat(lock_path)
                same = (now.st_ino, now.st_dev) == (mine.st_ino, mine.st_dev)
            except FileNotFoundError:
                same = False
        except BaseException:
            os.close(fd)
            raise
        if same:
            break
        os.close(fd)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock_path)          # while holding it: waiters re-check and retry
        os.close(fd)


def _clear_entry_path(final: Path) -> None:
    """Make room at an entry path for a new entry: a symbolic link there is never trusted
    and is removed (the link, not what it points to); a previous entry is moved aside and
    removed; any other file is refused."""
    try:
        st = os.lstat(final)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        os.unlink(final)
    elif stat.S_ISDIR(st.st_mode):
        key12 = final.name
        trash = final.with_name(f".old-{key12}-{uuid.uuid4().hex[:6]}")
        os.rename(final, trash)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        raise BuildError(f"{final} is a file, not a cache entry folder",
                         "move it away: chainsym never writes a file at that path")


def _usable(final: Path, key: str) -> tuple[dict | None, str | None]:
    """(manifest, None) for a valid entry that loads; (None, why) for a valid entry whose
    artifact does not load (damaged); (None, None) when there is no valid entry."""
    manifest = validate(final, key)
    if manifest is None:
        return None, None
    problem = verify(final, manifest, external=False)
    return (manifest, None) if problem is None else (None, problem)


def generate(spec: Spec, backend: str = "compiled", force: bool = False,
             root: Path | None = None, fast_math: bool = False) -> Artifact:
    """Return the artifact for ``spec``, building it when missing, stale, damaged or
    ``force``. A cache hit is an entry whose manifest and checksums match and whose
    artifact loads; a valid entry that does not load is rebuilt (``Artifact.note`` says so).
    A failing write under the cache root (read-only, full, file size limit, a file where a
    folder should be) is a one-line BuildError."""
    if backend not in ("compiled", "vm"):
        raise BuildError(f"unknown backend '{backend}'", "use --backend compiled or vm")
    root = default_root() if root is None else Path(root)
    if os.path.exists(root) and not os.path.isdir(root):
        raise BuildError(f"{root} is a file, not a folder",
                         "set CHAINSYM_GENERATED to a folder (or unset it for generated/)")
    comp = find_compiler() if backend == "compiled" else None
    flags = (FAST_FLAGS if fast_math else STRICT_FLAGS) if backend == "compiled" else ()
    key = cache_key(spec, backend, comp, flags)
    final = root / spec.name / key[:12]
    damaged = None
    if not force:
        manifest, damaged = _usable(final, key)
        if manifest is not None:
            with contextlib.suppress(OSError):
                tag_root(root)            # a root used by an earlier chainsym: mark it
            return Artifact(final, manifest, True)
    # Derive (and so find every spec error the derivation detects) before anything is
    # created under the cache root: a spec error leaves no lock, folder or temporary behind.
    import_casadi()
    derived = _derive(spec)
    try:
        root.mkdir(parents=True, exist_ok=True)
        tag_root(root)
        with _locked(root / spec.name / f".lock-{key[:12]}"):
            if not force:
                manifest, problem = _usable(final, key)   # another process may have built it
                if manifest is not None:
                    return Artifact(final, manifest, True)
                damaged = damaged or problem
            return _build_and_publish(spec, backend, comp, flags, key, root, final, derived,
                                      damaged)
    except OSError as exc:
        raise _fs_build_error(exc, root) from exc


def _build_and_publish(spec, backend, comp, flags, key, root, final, derived,
                       damaged) -> Artifact:
    tmp = final.with_name(f".tmp-{key[:12]}-{os.getpid()}-{uuid.uuid4().hex[:6]}")
    try:
        st = os.lstat(final)
        if not (stat.S_ISDIR(st.st_mode) or stat.S_ISLNK(st.st_mode)):
            _clear_entry_path(final)      # refuses a file before any work is done
    except FileNotFoundError:
        pass
    tmp.mkdir()
    try:
        try:
            manifest = _build(spec, backend, comp, flags, key, tmp, derived)
        except OSError as exc:
            raise _write_limit(tmp) or _fs_build_error(exc, root) from exc
        except RuntimeError as exc:        # CasADi failing to write a file
            limit = _write_limit(tmp)
            if limit is None:
                raise
            raise limit from exc
        problem = verify(tmp, manifest)
        if problem is not None:
            limit = _write_limit(tmp)
            if limit is not None:
                raise limit
            raise BuildError(f"the built artifact does not load: {problem}",
                             "check CC and the compiler installation, or use --backend vm; "
                             "report it with the kept source", source_dir=str(tmp))
        _clear_entry_path(final)
        os.rename(tmp, final)
    except BuildError as exc:
        limit = _write_limit(tmp) if exc.source_dir else None
        if exc.source_dir is None or limit is not None:
            shutil.rmtree(tmp, ignore_errors=True)   # nothing worth inspecting is left
        if limit is not None:
            raise limit from exc          # the compiler was stopped by the full disk or limit
        raise                   # a compiler failure keeps the folder: it holds the source
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    note = (f"the cached entry {final} did not load ({damaged}): rebuilt it"
            if damaged else None)
    return Artifact(final, manifest, False, note)


def _rename(f, name: str):
    """The exported, prefixed function, with common subexpressions merged: the emitted
    expressions are built piecewise, so the same sin(theta) can appear as separate nodes."""
    ca = import_casadi()
    ins = f.sx_in()
    return ca.Function(name, ins, ca.cse(f.call(ins)), f.name_in(), f.name_out())


def _describe(f) -> dict:
    return {
        "inputs": [{"name": f.name_in(i), "size": int(f.numel_in(i))} for i in range(f.n_in())],
        "outputs": [{"name": f.name_out(i), "size": int(f.numel_out(i))}
                    for i in range(f.n_out())],
        "ops": int(f.n_instructions()),
    }


def _derive(spec: Spec):
    """The derivation, refusing a non-transverse f; returns (derivation, seconds)."""
    from ..derivation.derive import derive, require_transverse
    t0 = time.perf_counter()
    d = derive(spec)
    require_transverse(d)
    return d, time.perf_counter() - t0


def _build(spec: Spec, backend: str, comp: Compiler | None, flags, key: str, tmp: Path,
           derived=None) -> dict:
    ca = import_casadi()
    from ..codegen.functions import emit
    d, seconds = derived if derived is not None else _derive(spec)
    times: dict[str, float] = {"derive_s": seconds}
    t0 = time.perf_counter()
    em = emit(d)
    times["emit_s"] = time.perf_counter() - t0
    prefix = f"cs{key[:10]}_"
    fns = {name: _rename(f, prefix + name) for name, f in em.functions.items()}
    artifacts: list[str] = []
    kernels: dict[str, dict] = {}
    t0 = time.perf_counter()
    if backend == "compiled":
        from ..codegen.cprint import kernel_source
        from ..codegen.kernel import plan
        cg = ca.CodeGenerator(GEN_C, {"with_header": True})
        for f in fns.values():
            cg.add(f)
        cg.generate(str(tmp) + os.sep)
        header = (f"/* Autogenerated by chainsym {__version__} from spec '{spec.name}' (model "
                  f"{spec.model_hash()[:16]}, key {key[:12]}); do not edit. */\n")
        for name in (GEN_C, GEN_C.replace(".c", ".h")):
            f = tmp / name
            f.write_text(header + f.read_text())
        sources = [GEN_C]
        for law, names in em.stage_names.items():
            L = em.layouts[law]
            p = plan({k: em.functions[v] for k, v in names.items() if k != "gam"}, law)
            tag = LAW_TAGS[law]
            src = f"kernel_{tag}.c"
            dims = {"ns": L.ns, "n": L.n, "nc": L.nc, "ng": L.ng, "nd": L.nd, "nout": L.nout}
            (tmp / src).write_text(kernel_source(p, em.functions["leader"], dims,
                                                 f"{prefix}{tag}", header))
            kernels[law] = {"source": src, "run": f"{prefix}{tag}_run",
                            "work": f"{prefix}{tag}_work_size", "info": f"{prefix}{tag}_info",
                            "nh": p.nh, "nk1": p.nk1, "nk2": p.nk2, "nq": p.nq}
            sources.append(src)
        shutil.copyfile(DRIVER, tmp / "driver.c")
        shutil.copyfile(KERNEL_COMMON, tmp / KERNEL_COMMON.name)
        times["codegen_s"] = time.perf_counter() - t0
        times["compile_s"] = compile_shared(comp, sources, LIB, flags, cwd=str(tmp))
        artifacts += [*sources, GEN_C.replace(".c", ".h"), "driver.c", KERNEL_COMMON.name, LIB]
    else:
        ser = ca.FileSerializer(str(tmp / VM_FILE))
        for name in sorted(fns):
            ser.pack(fns[name])
        del ser
        times["codegen_s"] = time.perf_counter() - t0
        times["compile_s"] = 0.0
        artifacts.append(VM_FILE)
    manifest = {
        "format": MANIFEST_FORMAT,
        "key": key,
        "spec_name": spec.name,
        "model_hash": spec.model_hash(),
        "backend": backend,
        "builder": builder(),
        "versions": {**_versions(), "compiler": comp.version if comp else None},
        "compiler": ({"path": comp.path, "target": comp.target, "openmp": comp.openmp}
                     if comp else None),
        "flags": list(flags),
        "prefix": prefix,
        "function_order": sorted(fns),
        "functions": {name: {"symbol": prefix + name, **_describe(fns[name])}
                      for name in sorted(fns)},
        "layouts": {law: L.as_dict() for law, L in em.layouts.items()},
        "stages": em.stage_names,
        "kernels": kernels,
        "times": times,
        "checks": [{"name": c.name, "passed": bool(c.passed), "figure": c.figure}
                   for c in d.checks],
        "artifacts": {name: _sha(tmp / name) for name in artifacts},
    }
    manifest["manifest_sha256"] = _manifest_digest(manifest)
    text = json.dumps(manifest, indent=2, sort_keys=True)
    (tmp / "manifest.json.part").write_text(text)
    os.rename(tmp / "manifest.json.part", tmp / "manifest.json")
    return manifest


@dataclass(frozen=True)
class Pruned:
    path: Path
    reason: str
    bytes: int


def _size(path: Path) -> int:
    total = 0
    for dirpath, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(dirpath, f)).st_size
            except OSError:
                pass
    return total


def _busy(lock_path: Path) -> bool:
    """True while a build holds the lock (a non-blocking attempt fails). A lock that cannot
    be opened (not a regular file, not readable) counts as held: its key is left alone."""
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)                      # closing releases a lock taken here
    return False


def _remove_idle_lock(lock_path: Path) -> None:
    """Remove a lock file no build holds: taken without waiting, checked to be still the
    file at its path, removed while held."""
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        mine, now = os.fstat(fd), os.lstat(lock_path)
        if (mine.st_ino, mine.st_dev) == (now.st_ino, now.st_dev):
            os.unlink(lock_path)
    except OSError:
        pass
    finally:
        os.close(fd)


def _stale_reason(versions: dict) -> str:
    changed = [f"{k} {versions.get(k)} -> {v}" for k, v in _versions().items()
               if versions.get(k) != v]
    return ("built by " + ", ".join(changed)) if changed else \
        "built by an earlier state of chainsym's code (same versions)"


def _looks_own(path: Path) -> str | None:
    """None when the real folder ``path`` holds only regular files with names chainsym
    writes into an entry or a build folder (or nothing), else why it does not."""
    try:
        with os.scandir(path) as it:
            for e in it:
                if e.is_symlink():
                    return f"holds a symbolic link ({e.name})"
                if not e.is_file(follow_symlinks=False):
                    return f"holds a folder or special file ({e.name})"
                if e.name not in OWN_FILES:
                    return f"holds a file chainsym does not write ({e.name})"
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    return None


def _classify(entry: Path, current: str) -> tuple[str, str, str | None]:
    """(kind, key12, why) of one name in a spec folder: kind is "lock", "remove" (why is
    the reason), "keep" (a chainsym entry in use, why None) or "foreign" (not chainsym's or
    not provably so, why says which)."""
    name = entry.name
    try:
        st = os.lstat(entry)
    except OSError:
        return "keep", "", None           # gone meanwhile
    is_dir, is_link = stat.S_ISDIR(st.st_mode), stat.S_ISLNK(st.st_mode)
    m = LOCK_RE.fullmatch(name)
    if m:
        return ("lock", m.group(1), None) if stat.S_ISREG(st.st_mode) else \
            ("foreign", m.group(1), "a lock name, but not a regular file")
    m = TMP_RE.fullmatch(name) or OLD_RE.fullmatch(name)
    key12 = m.group(1) if m else (name if KEY_RE.fullmatch(name) else None)
    if key12 is None:
        return "foreign", "", "not a name chainsym writes"
    if is_link:
        return "foreign", key12, "a symbolic link (never followed)"
    if not is_dir:
        return "foreign", key12, "not a folder"
    if m:
        why = _looks_own(entry)
        if why:
            return "foreign", key12, why
        return "remove", key12, ("left by an interrupted or failed build"
                                 if name.startswith(".tmp-") else "replaced entry")
    man = _read_manifest(entry)
    if man is None or man.get("format") != MANIFEST_FORMAT:
        why = _looks_own(entry)
        if why:
            return "foreign", key12, f"no valid manifest and {why}"
        return "remove", key12, "no valid manifest"
    if man.get("builder") != current:
        return "remove", key12, _stale_reason(man.get("versions") or {})
    if str(man.get("key", ""))[:12] != name:
        return "remove", key12, "its manifest is of another key (it can never be hit here)"
    if not _checksums_match(entry, man):
        return "remove", key12, "damaged (its files do not match their checksums)"
    return "keep", key12, None


def _prune_error(exc: OSError, root: Path, path: Path) -> OutputError:
    text = _fs_fault(exc, root, path)
    if text.startswith("cannot write"):
        text = f"cannot remove {path}: {exc.strerror or exc}"
    return OutputError(text, "prune a writable cache root (--root), or remount it read-write")


def prune(root: Path | None = None, dry_run: bool = False,
          kept: list | None = None) -> list[Pruned]:
    """Remove what the current chainsym can never use from a cache root: entries made by
    another chainsym/SymPy/CasADi version or code (their key can never be computed again),
    entries whose manifest is missing or does not match its digest or whose files do not
    match their checksums, and leftovers of interrupted or failed builds (.tmp-*, .old-*)
    and their idle locks. Entries of other compilers or flags are kept (switching CC back
    hits them). A build in progress (its lock held) is never touched.

    Only what chainsym provably wrote is removed: the root must hold chainsym's CACHEDIR.TAG
    (else OutputError); only folders named like a spec and, inside them, names of the
    forms chainsym writes (a 12-hex-digit key, .tmp-<key>-<pid>-<hex6>, .old-<key>-<hex6>,
    .lock-<key>) are looked at; a folder without a valid manifest is removed only when it
    holds nothing but files named as chainsym names them. Symbolic links are never
    followed or removed. Everything else is kept, and appended to ``kept`` as (path, why)
    when a list is given."""
    root = default_root() if root is None else Path(root)
    kept = [] if kept is None else kept
    if not os.path.lexists(root):
        return []
    if not os.path.isdir(root):
        raise OutputError(f"{root} is a file, not a folder",
                          "give the cache root with --root or CHAINSYM_GENERATED")
    if not is_tagged(root):
        raise OutputError(f"{root} is not a chainsym cache root (it has no CACHEDIR.TAG "
                          "written by chainsym); nothing removed",
                          f"give the cache root with --root; a root made by an earlier "
                          f"chainsym is marked by running chainsym generate with it once")
    current = builder()
    out: list[Pruned] = []
    try:
        names = sorted(os.listdir(root))
    except OSError as exc:
        raise _prune_error(exc, root, root) from exc
    for name in names:
        spec_dir = root / name
        if name == TAG:
            continue
        if not SPEC_DIR_RE.fullmatch(name) or not _is_real_dir(spec_dir):
            kept.append((spec_dir, "not chainsym's (not a spec folder)"))
            continue
        try:
            entries = sorted(os.listdir(spec_dir))
        except OSError as exc:
            kept.append((spec_dir, f"cannot be read ({exc.strerror or exc})"))
            continue
        locks = []
        remaining = set()
        for ename in entries:
            entry = spec_dir / ename
            kind, key12, why = _classify(entry, current)
            if kind == "lock":
                locks.append((entry, key12))
                continue
            if key12:
                remaining.add(key12)
            if kind == "foreign":
                kept.append((entry, f"not chainsym's: {why}"))
                continue
            if kind == "keep" or _busy(spec_dir / f".lock-{key12}"):
                continue
            out.append(Pruned(entry, why, _size(entry)))
            if dry_run:
                continue
            try:
                if KEY_RE.fullmatch(ename):   # out of the way in one step, then removed
                    trash = spec_dir / f".old-{key12}-{uuid.uuid4().hex[:6]}"
                    os.rename(entry, trash)
                else:
                    trash = entry
                shutil.rmtree(trash)
            except OSError as exc:
                raise _prune_error(exc, root, entry) from exc
            if not (os.path.lexists(spec_dir / key12)
                    or any(n.startswith((f".tmp-{key12}-", f".old-{key12}-"))
                           for n in os.listdir(spec_dir))):
                remaining.discard(key12)
        if dry_run:
            continue
        for lock, key12 in locks:         # locks of keys that have nothing left
            if key12 not in remaining:
                _remove_idle_lock(lock)
        with contextlib.suppress(OSError):
            spec_dir.rmdir()              # only when it is empty
    return out
