"""What an artifact's content key hashes.

The key hashes what the generated code depends on: the model and controller structure (the
spec's model hash, not the team, graph or initial states), the backend, the ``builder`` (the
versions of chainsym, SymPy and CasADi and chainsym's own code) and, for the compiled
backend, the compiler, its resolved target, its flags and whether it has OpenMP.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from importlib.metadata import version as _dist_version
from pathlib import Path
from typing import TYPE_CHECKING

from ..version import __version__

if TYPE_CHECKING:
    from ..model.spec import Spec
    from .compiler import Compiler

#: the subpackages whose code shapes an artifact: the spec records and the spec reader, the
#: derivation, the code generator (driver and kernel sources included) and the build
SHAPING_PACKAGES = ("model", "specfile", "derivation", "codegen", "artifacts")


def _lib_version(name: str) -> str:
    """A library's version without importing it (a cache hit need not load CasADi)."""
    mod = sys.modules.get(name)
    return getattr(mod, "__version__", None) or _metadata_version(name) or _dist_version(name)


def _metadata_version(name: str) -> str | None:
    """The ``Version:`` of the first ``<name>-*.dist-info/METADATA`` on sys.path (what
    importlib.metadata.version reads, without importing importlib.metadata and the email
    parser: a cache hit's budget), or None to ask importlib.metadata."""
    want = name.lower().replace("-", "_")
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for d in names:
            if not d.endswith(".dist-info") or d.split("-", 1)[0].lower().replace(
                    "-", "_").replace(".", "_") != want:
                continue
            try:
                with open(os.path.join(entry or ".", d, "METADATA"), encoding="utf-8") as fh:
                    for line in fh:
                        if line.startswith("Version:"):
                            return line.split(":", 1)[1].strip()
                        if not line.strip():
                            break
            except OSError:
                pass
            return None
    return None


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


def versions() -> dict[str, str]:
    """The versions of chainsym, SymPy and CasADi (a manifest records them)."""
    return {"chainsym": __version__, "sympy": _lib_version("sympy"),
            "casadi": _lib_version("casadi")}


def builder() -> str:
    """What the current chainsym installation puts into every key besides the spec and the
    compiler: its version, SymPy's and CasADi's, and its own code. An entry with another
    builder can never be hit again (see prune)."""
    payload = {**versions(), "code": code_fingerprint()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def cache_key(spec: Spec, backend: str, comp: Compiler | None, flags: tuple[str, ...]) -> str:
    """The content key of ``spec``'s artifact for ``backend`` (64 hex digits; an entry's
    folder is named by its first 12)."""
    return key_of(spec.model_hash(), backend, comp, flags)


def key_of(model_hash: str, backend: str, comp: Compiler | None, flags: tuple[str, ...],
           build_id: str | None = None) -> str:
    """``cache_key`` of a spec with model hash ``model_hash`` (``build_id``: ``builder()``
    when the caller has it already)."""
    from .backends import backend as backend_of
    payload = {"model": model_hash, "backend": backend,
               "builder": builder() if build_id is None else build_id}
    payload.update(backend_of(backend).key_parts(comp, flags))
    text = json.dumps(payload, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()
