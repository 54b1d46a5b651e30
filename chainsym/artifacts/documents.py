"""What a spec file validated to, remembered for the next cache hit of ``chainsym generate``.

A cache entry is found by the spec's name and model hash; computing the hash means reading
the spec, and reading it parses every expression with SymPy: most of a cache hit's time.
After a ``generate`` of a spec file, chainsym records under the cache root
(``.documents/<digest>.json``) the name and model hash that the file's exact bytes
validated to, keyed by those bytes and the builder (chainsym's, SymPy's and CasADi's
versions and the code of the spec reader, the derivation and the code generator: any change
of them is another digest). The next ``generate`` of the same bytes finds them by the digest
and goes straight to the entry, which is checked and loaded as every cache hit is (its key
still includes the compiler and flags found now); anything else (no record, no usable entry,
``--force``) takes the whole road. A file whose reading issued a warning is not recorded:
the warning would not be shown again.

The record also keeps what probing the C compiler found (its version, what -march=native
resolves to, OpenMP: three compiler runs, a third of a hit's time), with the compiler
program's resolved path, size, modification time and inode and the CPU's model and flags;
a hit reuses it only while all of those are unchanged, and probes again otherwise.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

from .keys import builder
from .names import default_root

if TYPE_CHECKING:
    from ..model.spec import Spec
    from .cache import Artifact

FOLDER = ".documents"
RECORD_RE = re.compile(r"[0-9a-f]{40}\.json")


def _record_path(root: Path, data: bytes, build_id: str | None = None) -> Path:
    build_id = builder() if build_id is None else build_id
    h = hashlib.sha256(build_id.encode() + b"\0" + data).hexdigest()
    return root / FOLDER / f"{h[:40]}.json"


def _compiler_signature() -> dict | None:
    """What a probe of the C compiler depends on: the program (resolved path, size,
    modification time, inode) and the CPU (-march=native), or None when unknown."""
    import shutil

    from .compiler import compiler_command
    path = shutil.which(compiler_command())
    if path is None:
        return None
    try:
        real = os.path.realpath(path)
        st = os.stat(real)
        cpu = [ln for ln in Path("/proc/cpuinfo").read_text().splitlines()
               if ln.startswith(("vendor_id", "model name", "flags", "cpu family", "model\t"))]
    except OSError:
        return None
    if not cpu:
        return None
    cpu = sorted(set(cpu))
    return {"cc": path, "real": real, "size": st.st_size, "mtime_ns": st.st_mtime_ns,
            "ino": st.st_ino, "cpu": hashlib.sha256("\n".join(cpu).encode()).hexdigest()}


def _known_compiler(record: dict):
    """The Compiler a record keeps, when its signature is today's; else None."""
    from .compiler import Compiler
    c = record.get("compiler")
    if not isinstance(c, dict) or c.get("signature") is None:
        return None
    if c["signature"] != _compiler_signature():
        return None
    try:
        return Compiler(str(c["path"]), str(c["version"]), str(c["target"]), bool(c["openmp"]))
    except KeyError:
        return None


def _source(spec_arg: str) -> Path | None:
    """The file ``spec_arg`` names (a path, else a bundled spec), or None."""
    from ..errors import SpecError
    from ..specfile.bundled import resolve
    try:
        path = Path(resolve(spec_arg))
    except SpecError:
        return None
    return path if path.is_file() else None


def recalled(spec_arg: str, backend="compiled", fast_math: bool = False,
             root: Path | None = None) -> Artifact | None:
    """The cache hit of the spec file ``spec_arg`` from its record, or None (no record, or
    no usable entry for it)."""
    from .cache import cached
    root = default_root() if root is None else Path(root)
    path = _source(spec_arg)
    if path is None:
        return None
    build_id = builder()
    try:
        record = json.loads(_record_path(root, path.read_bytes(), build_id).read_text())
        name, model_hash = record["name"], record["model_hash"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if not (isinstance(name, str) and isinstance(model_hash, str)):
        return None
    from .backends import backend as backend_of
    comp = _known_compiler(record) if backend_of(backend, fast_math).name == "compiled" \
        else None
    art = cached(name, model_hash, backend, root, fast_math, build_id, comp)
    if art is None or art.manifest.spec_name != name or art.manifest.model_hash != model_hash:
        return None
    return art


class Reading:
    """The reading of one spec file (``reading``): ``spec`` once read; ``remember()`` after
    its artifact is in the cache records it (unless the reading warned)."""

    def __init__(self, spec_arg: str, root: Path | None):
        self.path = _source(spec_arg)
        self.data = None
        if self.path is not None:
            with contextlib.suppress(OSError):
                self.data = self.path.read_bytes()
        self.root = default_root() if root is None else Path(root)
        self.spec: Spec | None = None
        self.warned = False

    def remember(self, art=None) -> None:
        """Record the spec's name and model hash for these bytes (best effort); with the
        compiled artifact ``art``, the compiler its key was made with."""
        if self.spec is None or self.data is None or self.warned:
            return
        from ..errors import OutputError
        from ..fileio import atomic_write
        target = _record_path(self.root, self.data)
        record = {"name": self.spec.name, "model_hash": self.spec.model_hash(),
                  "builder": builder()}
        if art is not None and art.manifest.backend == "compiled":
            from .compiler import find_compiler
            comp = find_compiler()               # the one this process found (cached)
            record["compiler"] = {"signature": _compiler_signature(), "path": comp.path,
                                  "version": comp.version, "target": comp.target,
                                  "openmp": comp.openmp}
        text = json.dumps(record)
        with contextlib.suppress(OSError, OutputError):
            # the same bytes read again (another process may have changed the file)
            if self.path.read_bytes() != self.data:
                return
            os.makedirs(target.parent, exist_ok=True)
            atomic_write(target, text)


def stale_records(root: Path, current: str) -> list[Path]:
    """The records under ``root`` that the builder ``current`` can never read again (made
    by another chainsym, SymPy, CasADi or code, or not readable as a record): ``prune``
    removes them. Only regular files named as chainsym names them are considered."""
    folder = root / FOLDER
    out = []
    try:
        names = sorted(os.listdir(folder))
    except OSError:
        return []
    for name in names:
        path = folder / name
        if not (RECORD_RE.fullmatch(name) and path.is_file() and not path.is_symlink()):
            continue
        try:
            record = json.loads(path.read_text())
            ok = isinstance(record, dict) and record.get("builder") == current
        except (OSError, ValueError):
            ok = False
        if not ok:
            out.append(path)
    return out


@contextlib.contextmanager
def reading(spec_arg: str, root: Path | None = None):
    """Read the spec inside the block (set ``.spec``); the warnings it issues are shown as
    they would have been, and mark the reading as not to be remembered."""
    r = Reading(spec_arg, root)
    try:
        with warnings.catch_warnings(record=True) as seen:
            yield r
    finally:
        r.warned = bool(seen)
        for w in seen:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno, w.file, w.line)
