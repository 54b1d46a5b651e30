"""The file promises every writer of chainsym keeps, in one place: a lock held while a key
is built or a folder is written (``locked``, ``held``), a file replaced only whole
(``replace_file``, ``atomic_write``) and a folder published only whole (built in the
temporary sibling ``temp_folder`` gives, removed on any failure; ``publish_dir`` swaps it in
with renameat2 where the C library has it, replacing a previous folder only when its owner
says it may). Nothing here imports the rest of chainsym but its errors, so every layer may
use it.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import hashlib
import os
import re
import shutil
import tempfile
import uuid
from pathlib import Path
from typing import IO, Callable

from .errors import OutputError

#: rename errors that mean "the destination exists (and is not empty)"
_EXISTS = (errno.ENOTEMPTY, errno.EEXIST)
#: longest folder name used as is in temporary names (longer ones are hashed)
_NAME_IN_TEMP = 200
#: the temporary and set-aside names temp_sibling makes
LEFTOVER_RE = re.compile(r"^(?P<prefix>\..+)\.(?P<kind>tmp|old)-(?P<pid>\d+)-[0-9a-f]{8}$")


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


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (read a MiB at a time)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _shown(path: Path) -> str:
    """``path`` as text that can always be printed (undecodable bytes escaped)."""
    return os.fsencode(path).decode("utf-8", "backslashreplace")


# ---- publishing a folder -----------------------------------------------------------------
def temp_prefix(name: str) -> str:
    """The start of the temporary names of a folder ``name`` being published: ``.NAME``, or
    for a long name its first 180 bytes and a hash of the whole (temporary names fit
    NAME_MAX). A name that is not UTF-8 (its bytes kept by surrogate escapes) stays so."""
    raw = os.fsencode(name)
    if len(raw) <= _NAME_IN_TEMP:
        return f".{name}"
    digest = hashlib.sha256(raw).hexdigest()[:16]
    return f".{os.fsdecode(raw[:180].decode('utf-8', 'ignore').encode())}~{digest}"


def temp_sibling(out_dir: Path, kind: str) -> Path:
    """A new name beside ``out_dir``: ``.NAME.KIND-PID-XXXXXXXX`` (KIND tmp or old)."""
    return out_dir.with_name(f"{temp_prefix(out_dir.name)}.{kind}-{os.getpid()}-"
                             f"{uuid.uuid4().hex[:8]}")


@contextlib.contextmanager
def temp_folder(out_dir: Path, error: Callable[[OSError], Exception] | None = None,
                tmp: Path | None = None, parents: bool = False,
                keep: Callable[[BaseException], bool] = lambda exc: False):
    """A new folder to build ``out_dir`` in and publish from (``tmp``, by default
    ``temp_sibling(out_dir, "tmp")``; ``parents``: its parent made first when missing),
    removed when the block fails (unless ``keep(exc)``); an OSError leaves as ``error(exc)``."""
    tmp = temp_sibling(out_dir, "tmp") if tmp is None else tmp
    try:
        if parents:
            tmp.parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
    except OSError as exc:
        if error is None:
            raise
        raise error(exc) from exc
    try:
        yield tmp
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if error is None:
            raise
        raise error(exc) from exc
    except BaseException as exc:
        if not keep(exc):
            shutil.rmtree(tmp, ignore_errors=True)
        raise


def alive(pid: int) -> bool:
    """Whether the process ``pid`` (of a leftover's name) may still be writing."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OverflowError, ValueError, OSError):
        return False
    return True


def _load_exchange():
    """``exchange(a, b)``: swap two paths atomically with renameat2(RENAME_EXCHANGE) (Linux,
    glibc >= 2.28), or None when the C library has no renameat2."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    at_fdcwd, rename_exchange = -100, 2

    def exchange(a: Path, b: Path) -> None:
        if fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err), str(b))
    return exchange


_exchange = _load_exchange()
#: errors of renameat2 meaning "not supported here" (old kernel, file system without it)
_NO_EXCHANGE = (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP)


def publish_dir(tmp: Path, out_dir: Path, may_replace: Callable[[Path], bool],
                refusal: Callable[[Path], Exception], attempts: int = 50,
                aside: Callable[[Path], Path] | None = None) -> None:
    """Rename the finished folder ``tmp`` to ``out_dir``, replacing a previous folder there
    only when ``may_replace(out_dir)`` (otherwise ``refusal(out_dir)`` is raised).
    ``aside(out_dir)`` names where a previous folder is set aside before it is removed
    (default ``temp_sibling(out_dir, "old")``), so that its owner recognises a leftover.

    With renameat2 the two folders are swapped in one step and the previous one (now at
    ``tmp``) is removed. Without it the previous folder is first moved aside (and deleted once
    the new one is in place, or put back when the rename fails). A concurrent writer may put
    its own folder in place meanwhile: then the rename reports that ``out_dir`` exists and
    the loop replaces that one in turn, so the last writer wins and no folder is left behind.
    A folder at ``out_dir`` that ``may_replace`` refuses is never replaced; OSError
    propagates."""
    aside = aside or (lambda p: temp_sibling(p, "old"))
    for _ in range(attempts):
        try:
            os.rename(tmp, out_dir)
            return
        except OSError as exc:
            if exc.errno not in _EXISTS or not out_dir.is_dir():
                raise
        if not may_replace(out_dir):
            raise refusal(out_dir)
        done = None if _exchange is None else _swap_in(tmp, out_dir, may_replace, refusal,
                                                       aside)
        if done is None:
            done = _rename_in(tmp, out_dir, may_replace, aside)
        if done:
            return
    raise OSError(errno.EBUSY, "the folder kept being replaced by other writers")


def _swap_in(tmp: Path, out_dir: Path, may_replace: Callable[[Path], bool],
             refusal: Callable[[Path], Exception],
             aside: Callable[[Path], Path]) -> bool | None:
    """Swap ``tmp`` with the folder at ``out_dir`` (renameat2) and remove the previous one:
    True when done, False when it went meanwhile, None where swapping is not supported."""
    global _exchange
    try:
        _exchange(tmp, out_dir)
    except FileNotFoundError:
        return False                               # another writer moved it meanwhile
    except OSError as exc:
        if exc.errno not in _NO_EXCHANGE:
            raise
        _exchange = None                           # not supported here: two renames
        return None
    if not may_replace(tmp):                       # a folder came in since the check
        _exchange(tmp, out_dir)
        raise refusal(out_dir)
    old = aside(out_dir)
    if not rename_quietly(tmp, old):
        old = tmp
    shutil.rmtree(old, ignore_errors=True)
    return True


def _rename_in(tmp: Path, out_dir: Path, may_replace: Callable[[Path], bool],
               aside: Callable[[Path], Path]) -> bool:
    """Set the folder at ``out_dir`` aside, rename ``tmp`` into place and remove the
    previous one: True when done, False when another writer got in between."""
    trash = aside(out_dir)
    try:
        os.rename(out_dir, trash)
    except FileNotFoundError:
        return False                               # another writer moved it meanwhile
    try:
        os.rename(tmp, out_dir)
    except OSError as exc:
        if exc.errno in _EXISTS:                   # another writer's folder came in first
            shutil.rmtree(trash, ignore_errors=True)
            return False
        # keep the previous results: put them back, or leave them set aside (the next
        # write restores them) unless another run's results took their place
        if not rename_quietly(trash, out_dir) and may_replace(out_dir):
            shutil.rmtree(trash, ignore_errors=True)
        raise
    shutil.rmtree(trash, ignore_errors=True)
    return True


def rename_quietly(src: Path, dst: Path) -> bool:
    """os.rename, False instead of an OSError."""
    try:
        os.rename(src, dst)
    except OSError:
        return False
    return True
