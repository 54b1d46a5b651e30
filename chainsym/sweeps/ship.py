"""An artifact carried to workers that do not share the client's disk.

``pack`` tars a cache entry's folder into bytes on the client; ``install`` (on a worker)
returns the entry from the worker's own cache root (its CHAINSYM_GENERATED) when it is
there and valid, and otherwise unpacks the bytes into a temporary folder under the root,
checks the manifest, checksums and library like any cache entry (artifacts.manifest,
artifacts.verify) and renames it into place under chainsym's build lock of that key.
"""

from __future__ import annotations

import io
import os
import shutil
import tarfile
import uuid
from pathlib import Path

from ..errors import BuildError

#: entries already installed or checked in this worker process: (root, key) -> Artifact
_READY: dict = {}


def pack(artifact) -> bytes:
    """The files of ``artifact``'s folder as an uncompressed tar (names only, no folders)."""
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w") as tar:
        for p in sorted(Path(artifact.path).iterdir()):
            if p.is_file() and not p.is_symlink():
                tar.add(p, arcname=p.name, recursive=False)
    return buf.getvalue()


def _unpack(blob: bytes, into: Path) -> None:
    with tarfile.open(fileobj=io.BytesIO(blob), mode="r") as tar:
        for member in tar.getmembers():
            if not member.isfile() or "/" in member.name or member.name.startswith("."):
                raise BuildError(f"the shipped artifact holds an unexpected entry "
                                 f"{member.name!r}", "rerun the sweep; report it if it "
                                 "happens again")
            src = tar.extractfile(member)
            with open(into / member.name, "wb") as fh:
                shutil.copyfileobj(src, fh)
            os.chmod(into / member.name, member.mode & 0o755)


def install(spec_name: str, key: str, blob: bytes, root: Path | None = None):
    """The Artifact of ``key`` in this process's cache root, installed from ``blob`` when
    missing or unusable. Raises BuildError when the shipped entry does not check out."""
    from ..artifacts.cache import Artifact, usable
    from ..fileio import locked
    from ..artifacts.faults import fs_build_error
    from ..artifacts.names import default_root, tag_root
    root = Path(default_root() if root is None else root).resolve()
    ready = _READY.get((root, key))
    if ready is not None and ready.path.is_dir():
        return ready
    final = root / spec_name / key[:12]
    manifest, _ = usable(final, key)
    if manifest is None:
        try:
            root.mkdir(parents=True, exist_ok=True)
            tag_root(root)
            with locked(root / spec_name / f".lock-{key[:12]}"):
                manifest, _ = usable(final, key)
                if manifest is None:
                    manifest = _publish(blob, key, final)
        except OSError as exc:
            raise fs_build_error(exc, root) from exc
    art = Artifact(final, manifest, True)
    _READY[(root, key)] = art
    return art


def _publish(blob: bytes, key: str, final: Path):
    from ..artifacts.cache import publish_entry, usable
    from ..fileio import temp_folder
    tmp = final.with_name(f".tmp-{key[:12]}-{os.getpid()}-{uuid.uuid4().hex[:6]}")
    with temp_folder(final, tmp=tmp, parents=True):
        _unpack(blob, tmp)
        manifest, problem = usable(tmp, key)
        if manifest is None:
            raise BuildError(f"the artifact shipped to this worker does not check out "
                             f"({problem or 'manifest or checksums differ'})",
                             "rebuild it on the client with chainsym generate --force")
        publish_entry(tmp, final)
    return manifest
