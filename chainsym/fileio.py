"""The file promises every writer of chainsym keeps, in one place: a lock held while a key
is built or a folder is written (``locked``, ``held``) and a file replaced only whole
(``replace_file``, ``atomic_write``). Nothing here imports the rest of chainsym but its errors, so every layer
may use it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
from pathlib import Path
from typing import IO, Callable

from .errors import OutputError


def _open_lock(lock_path: Path, blocking: bool) -> int | None:
    """The fd of ``lock_path`` locked exclusively, or None when ``blocking`` is False and
    another process holds it. A lock file that was removed (by its holder, see ``locked``)
    while this process waited is opened again, so two processes never hold two inodes."""
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
    op = fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB)
    while True:
        fd = os.open(lock_path, flags, 0o644)
        try:
            try:
                fcntl.flock(fd, op)
            except BlockingIOError:
                os.close(fd)
                return None
            mine = os.fstat(fd)
            try:
                now = os.lstat(lock_path)
                same = (now.st_ino, now.st_dev) == (mine.st_ino, mine.st_dev)
            except FileNotFoundError:
                same = False
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise
        if same:
            return fd
        os.close(fd)


@contextlib.contextmanager
def locked(lock_path: Path):
    """Hold the lock file ``lock_path`` (waiting for it). The holder removes the file before
    releasing it, so none is left behind."""
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    fd = _open_lock(lock_path, blocking=True)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock_path)          # while holding it: waiters re-check and retry
        os.close(fd)


class Held:
    """A lock taken without waiting (``held``) and kept until ``release``: the writer of a
    folder that another process must not write at the same time."""

    def __init__(self, path: Path, fd: int):
        self.path, self._fd = path, fd

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            os.close(self._fd)
            self._fd = None


def held(lock_path: Path, busy: OutputError) -> Held:
    """Take ``lock_path`` now, or raise ``busy`` when another process holds it."""
    fd = _open_lock(lock_path, blocking=False)
    if fd is None:
        raise busy
    return Held(lock_path, fd)


def replace_file(path: Path, write: Callable[[IO], object], binary: bool = True,
                 mode: int | None = None) -> None:
    """Replace ``path`` by what ``write(fh)`` writes: into a temporary file in the same
    folder, fsynced and renamed into place, so a reader sees the old file or the new one and
    never a part; the temporary file is removed on any failure (OSError propagates).
    ``mode``: the new file's permissions (default: the old file's, or 0o644)."""
    path = Path(path)
    if mode is None:
        mode = path.stat().st_mode & 0o7777 if path.exists() else 0o644
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name[:200]}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w",
                       **({} if binary else {"encoding": "utf-8"})) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write(path: Path, data: str | bytes, hint: str = "choose a writable location",
                 mode: int | None = None) -> None:
    """``replace_file`` with text or bytes; a failure is an OutputError naming the file and
    the fix ``hint``."""
    try:
        replace_file(path, lambda fh: fh.write(data), isinstance(data, bytes), mode)
    except (OSError, UnicodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(f"cannot write {_shown(path)}: {why}", hint) from exc


def _shown(path: Path) -> str:
    """``path`` as text that can always be printed (undecodable bytes escaped)."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")
