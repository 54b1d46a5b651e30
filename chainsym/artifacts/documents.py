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
    art = cached(name, model_hash, backend, root, fast_math, build_id)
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

    def remember(self) -> None:
        """Record the spec's name and model hash for these bytes (best effort)."""
        if self.spec is None or self.data is None or self.warned:
            return
        from ..errors import OutputError
        from ..fileio import atomic_write
        target = _record_path(self.root, self.data)
        text = json.dumps({"name": self.spec.name, "model_hash": self.spec.model_hash(),
                           "builder": builder()})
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
