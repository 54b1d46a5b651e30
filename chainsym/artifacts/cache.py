"""Hash-keyed artifacts: ``generated/<spec-name>/<hash12>/``.

``generate`` returns the artifact of a spec: a cache hit when the entry of its content key
(artifacts.keys) has a matching manifest and checksums and its artifact loads
(artifacts.manifest, artifacts.verify); otherwise a build (artifacts.build) in a temporary
folder that is renamed into place only after it has been loaded and checked. A file lock
serialises concurrent builds of one key; an entry that does not match or no longer loads is
rebuilt, never trusted. The root is marked with chainsym's CACHEDIR.TAG (artifacts.names);
``prune`` (artifacts.prune) removes what can never be used again.
"""

from __future__ import annotations

import contextlib
import os
import stat
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import BuildError
from ..fileio import locked, publish_dir, temp_folder
from .backends import backend as backend_of
from .backends import verify
from .faults import fs_build_error, write_limit
from .keys import key_of
from .manifest import Manifest, validate
from .names import LIB, default_root, tag_root
from .verify import import_casadi

if TYPE_CHECKING:       # a cache hit imports neither the Spec records nor the build (SymPy)
    from ..model.spec import Spec

#: names the command line and the runtime import from here


@dataclass(frozen=True)
class Artifact:
    """A published cache entry: its folder, its manifest, whether it was a cache hit, and
    why a cached entry was rebuilt (None when it was not)."""
    path: Path
    manifest: Manifest
    hit: bool
    note: str | None = None

    @property
    def backend(self) -> str:
        return self.manifest.backend

    @property
    def library(self) -> Path:
        return self.path / LIB


def clear_entry_path(final: Path) -> None:
    """Make room at an entry path for a new entry: a symbolic link there is never trusted
    and is removed (the link, not what it points to); any other file is refused; a previous
    entry folder stays (``publish_entry`` swaps it out)."""
    try:
        st = os.lstat(final)
    except FileNotFoundError:
        return
    if stat.S_ISLNK(st.st_mode):
        os.unlink(final)
    elif not stat.S_ISDIR(st.st_mode):
        raise BuildError(f"{final} is a file, not a cache entry folder",
                         "move it away: chainsym never writes a file at that path")


def publish_entry(tmp: Path, final: Path) -> None:
    """Put the checked build folder ``tmp`` in place at ``final`` (holding the key's lock):
    a previous entry is swapped out in one step where the C library can, set aside as
    ``.old-<key12>-<hex6>`` and removed."""
    clear_entry_path(final)
    publish_dir(tmp, final, may_replace=lambda p: True, refusal=lambda p: BuildError(
        f"{p} could not be replaced", "remove it and build again"),
        aside=lambda p: p.with_name(f".old-{p.name}-{uuid.uuid4().hex[:6]}"))


def usable(final: Path, key: str) -> tuple[Manifest | None, str | None]:
    """(manifest, None) for a valid entry that loads; (None, why) for a valid entry whose
    artifact does not load (damaged); (None, None) when there is no valid entry."""
    manifest = validate(final, key)
    if manifest is None:
        return None, None
    problem = verify(final, manifest, external=False)
    return (manifest, None) if problem is None else (None, problem)


def generate(spec: Spec, backend="compiled", force: bool = False,
             root: Path | None = None, fast_math: bool = False) -> Artifact:
    """Return the artifact for ``spec``, building it when missing, stale, damaged or
    ``force``. A cache hit is an entry whose manifest and checksums match and whose
    artifact loads; a valid entry that does not load is rebuilt (``Artifact.note`` says so).
    A failing write under the cache root (read-only, full, file size limit, a file where a
    folder should be) is a one-line BuildError."""
    from .build import derive
    root, backend, comp, flags, key, final = _entry(spec.name, spec.model_hash(), backend,
                                                    root, fast_math)
    damaged = None
    if not force:
        manifest, damaged = usable(final, key)
        if manifest is not None:
            with contextlib.suppress(OSError):
                tag_root(root)            # a root used by an earlier chainsym: mark it
            return Artifact(final, manifest, True)
    # Derive (and so find every spec error the derivation detects) before anything is
    # created under the cache root: a spec error leaves no lock, folder or temporary behind.
    import_casadi()
    derived = derive(spec)
    try:
        root.mkdir(parents=True, exist_ok=True)
        tag_root(root)
        with locked(root / spec.name / f".lock-{key[:12]}"):
            if not force:
                manifest, problem = usable(final, key)   # another process may have built it
                if manifest is not None:
                    return Artifact(final, manifest, True)
                damaged = damaged or problem
            return _build_and_publish(spec, backend, comp, flags, key, root, final, derived,
                                      damaged)
    except OSError as exc:
        raise fs_build_error(exc, root) from exc


def _entry(name: str, model_hash: str, backend, root: Path | None, fast_math: bool,
           build_id: str | None = None, comp=None):
    """(root, backend name, compiler, flags, key, entry folder) of a spec's artifact."""
    kind = backend_of(backend, fast_math)
    root = default_root() if root is None else Path(root)
    if os.path.exists(root) and not os.path.isdir(root):
        raise BuildError(f"{root} is a file, not a folder",
                         "set CHAINSYM_GENERATED to a folder (or unset it for generated/)")
    comp, flags = kind.toolchain(fast_math, comp)
    key = key_of(model_hash, kind.name, comp, flags, build_id)
    return root, kind.name, comp, flags, key, root / name / key[:12]


def cached(name: str, model_hash: str, backend="compiled", root: Path | None = None,
           fast_math: bool = False, build_id: str | None = None,
           comp=None) -> Artifact | None:
    """The cache hit of ``generate`` for a spec known by its name and model hash (without
    the spec itself: no SymPy), or None when there is no usable entry (``generate`` then
    builds, or rebuilds a damaged entry, and says why). ``comp``: the compiler as found
    before (artifacts/documents.py), instead of probing it again."""
    root, _, _, _, key, final = _entry(name, model_hash, backend, root, fast_math, build_id,
                                       comp)
    manifest, _ = usable(final, key)
    if manifest is None:
        return None
    with contextlib.suppress(OSError):
        tag_root(root)
    return Artifact(final, manifest, True)


def _build_checked(spec, backend, comp, flags, key, root, tmp, derived) -> Manifest:
    """Build the entry into ``tmp`` and check that it loads; a write cut short by the file
    size limit or a full disk is said as such."""
    from .build import build
    try:
        manifest = build(spec, backend, comp, flags, key, tmp, derived)
    except OSError as exc:
        raise write_limit(tmp) or fs_build_error(exc, root) from exc
    except RuntimeError as exc:        # CasADi failing to write a file
        limit = write_limit(tmp)
        if limit is None:
            raise
        raise limit from exc
    problem = verify(tmp, manifest)
    if problem is not None:
        limit = write_limit(tmp)
        if limit is not None:
            raise limit
        raise BuildError(f"the built artifact does not load: {problem}",
                         "check CC and the compiler installation, or use --backend vm; "
                         "report it with the kept source", source_dir=str(tmp))
    return manifest


def _kept(exc: BaseException) -> bool:
    """Whether a failed build's folder is kept: a compiler failure's, which holds the
    source (a BuildError naming it); nothing else is worth inspecting."""
    return isinstance(exc, BuildError) and exc.source_dir is not None


def _build_and_publish(spec, backend, comp, flags, key, root, final, derived,
                       damaged) -> Artifact:
    tmp = final.with_name(f".tmp-{key[:12]}-{os.getpid()}-{uuid.uuid4().hex[:6]}")
    try:
        st = os.lstat(final)
        if not (stat.S_ISDIR(st.st_mode) or stat.S_ISLNK(st.st_mode)):
            clear_entry_path(final)      # refuses a file before any work is done
    except FileNotFoundError:
        pass
    with temp_folder(final, tmp=tmp, keep=_kept):
        try:
            manifest = _build_checked(spec, backend, comp, flags, key, root, tmp, derived)
            publish_entry(tmp, final)
        except BuildError as exc:
            limit = write_limit(tmp) if exc.source_dir else None
            if limit is not None:
                raise limit from exc      # the compiler was stopped by the full disk or limit
            raise               # a compiler failure keeps the folder (_kept): it holds the source
    note = (f"the cached entry {final} did not load ({damaged}): rebuilt it"
            if damaged else None)
    return Artifact(final, manifest, False, note)
