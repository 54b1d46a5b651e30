"""Hash-keyed artifacts: ``generated/<spec-name>/<hash12>/``.

The key hashes what the generated code depends on (the model and controller structure, not
the team, graph or initial states), the versions of chainsym, SymPy and CasADi, the compiler,
its resolved target and flags, and the backend. A build happens in a temporary folder that is
renamed into place; a file lock serialises concurrent builds of one key; an entry whose
manifest or checksums do not match is rebuilt, never loaded.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import sys
from importlib.metadata import version as _dist_version

from .. import __version__
from ..errors import BuildError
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


@dataclass(frozen=True)
class Artifact:
    path: Path
    manifest: dict
    hit: bool

    @property
    def backend(self) -> str:
        return self.manifest["backend"]

    @property
    def library(self) -> Path:
        return self.path / LIB


def default_root() -> Path:
    return Path(os.environ.get("CHAINSYM_GENERATED", "generated"))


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


def code_fingerprint() -> str:
    """Hash of chainsym's own code that shapes an artifact (derivation, emission, driver)."""
    pkg = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for sub in ("model", "derivation", "codegen", "codegen/c", "artifacts"):
        for f in sorted((pkg / sub).glob("*")):
            if f.suffix in (".py", ".c", ".h"):
                h.update(f.name.encode())
                h.update(f.read_bytes())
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


def validate(path: Path, key: str) -> dict | None:
    """The manifest when the entry at ``path`` is complete and untampered, else None."""
    try:
        manifest = json.loads((path / "manifest.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) \
            or manifest.get("manifest_sha256") != _manifest_digest(manifest):
        return None                       # edited, or not a manifest at all
    if manifest.get("format") != MANIFEST_FORMAT or manifest.get("key") != key:
        return None
    for name, digest in manifest.get("artifacts", {}).items():
        f = path / name
        if not f.is_file() or _sha(f) != digest:
            return None
    return manifest


@contextlib.contextmanager
def _locked(lock_path: Path):
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def generate(spec: Spec, backend: str = "compiled", force: bool = False,
             root: Path | None = None, fast_math: bool = False) -> Artifact:
    """Return the artifact for ``spec``, building it when missing, stale or ``force``."""
    if backend not in ("compiled", "vm"):
        raise BuildError(f"unknown backend '{backend}'", "use --backend compiled or vm")
    root = default_root() if root is None else Path(root)
    comp = find_compiler() if backend == "compiled" else None
    flags = (FAST_FLAGS if fast_math else STRICT_FLAGS) if backend == "compiled" else ()
    key = cache_key(spec, backend, comp, flags)
    final = root / spec.name / key[:12]
    if not force:
        manifest = validate(final, key)
        if manifest is not None:
            return Artifact(final, manifest, True)
    # Derive (and so find every spec error the derivation detects) before anything is
    # created under the cache root: a spec error leaves no lock, folder or temporary behind.
    derived = _derive(spec)
    with _locked(root / spec.name / f".lock-{key[:12]}"):
        if not force:
            manifest = validate(final, key)   # another process may have built it meanwhile
            if manifest is not None:
                return Artifact(final, manifest, True)
        tmp = root / spec.name / f".tmp-{key[:12]}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        tmp.mkdir(parents=True)
        try:
            manifest = _build(spec, backend, comp, flags, key, tmp, derived)
            if final.exists():
                trash = final.with_name(f".old-{key[:12]}-{uuid.uuid4().hex[:6]}")
                os.rename(final, trash)
                shutil.rmtree(trash, ignore_errors=True)
            os.rename(tmp, final)
        except BuildError:
            raise                   # the temporary folder is kept: it holds the failing source
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return Artifact(final, manifest, False)


def _rename(f, name: str):
    """The exported, prefixed function, with common subexpressions merged: the emitted
    expressions are built piecewise, so the same sin(theta) can appear as separate nodes."""
    import casadi as ca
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
    import casadi as ca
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
        from ..codegen.kernel import kernel_source, plan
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
    """True while a build holds the lock (a non-blocking attempt fails)."""
    if not lock_path.exists():
        return False
    with open(lock_path, "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(fh, fcntl.LOCK_UN)
        return False


def _stale_reason(versions: dict) -> str:
    changed = [f"{k} {versions.get(k)} -> {v}" for k, v in _versions().items()
               if versions.get(k) != v]
    return ("built by " + ", ".join(changed)) if changed else \
        "built by an earlier state of chainsym's code (same versions)"


def prune(root: Path | None = None, dry_run: bool = False) -> list[Pruned]:
    """Remove what the current chainsym can never use from a cache root: entries made by
    another chainsym/SymPy/CasADi version or code (their key can never be computed again),
    entries whose manifest is missing or does not match its digest, and leftovers of
    interrupted or failed builds (.tmp-*, .old-*) and their idle locks. Entries of other
    compilers or flags are kept (switching CC back hits them). A build in progress (its
    lock held) is never touched."""
    root = default_root() if root is None else Path(root)
    if not root.is_dir():
        return []
    current = builder()
    out: list[Pruned] = []
    for spec_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for entry in sorted(spec_dir.iterdir()):
            name = entry.name
            if name.startswith(".lock-"):
                continue
            key12 = name.split("-")[1] if name.startswith((".tmp-", ".old-")) else name
            if _busy(spec_dir / f".lock-{key12}"):
                continue
            reason = None
            if name.startswith(".tmp-"):
                reason = "left by an interrupted or failed build"
            elif name.startswith(".old-"):
                reason = "replaced entry"
            elif entry.is_dir():
                try:
                    man = json.loads((entry / "manifest.json").read_text())
                except (OSError, ValueError):
                    man = None
                if not isinstance(man, dict) or \
                        man.get("manifest_sha256") != _manifest_digest(man):
                    reason = "no valid manifest"
                elif man.get("builder") != current:
                    reason = _stale_reason(man.get("versions") or {})
            if reason is None:
                continue
            out.append(Pruned(entry, reason, _size(entry) if entry.is_dir() else 0))
            if not dry_run:
                shutil.rmtree(entry, ignore_errors=True)
        if not dry_run:
            # locks of keys that have no entry left, then the folder when it is empty
            for lock in spec_dir.glob(".lock-*"):
                key12 = lock.name[len(".lock-"):]
                if not (spec_dir / key12).exists() and not _busy(lock):
                    try:
                        lock.unlink()
                    except OSError:
                        pass
            try:
                spec_dir.rmdir()
            except OSError:
                pass
    return out
