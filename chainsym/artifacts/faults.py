"""File-system faults under a cache root as one-line errors.

A failing write (read-only root, full disk, file size limit, a file where a folder should
be) becomes one line naming the path; ``write_limit`` recognises the truncated files that
CasADi's code generator and serialiser leave without reporting a failing write.
"""

from __future__ import annotations

import errno
import os
import resource
import stat
from pathlib import Path

from ..errors import BuildError
from .names import is_regular


def _blocker(path: Path) -> Path | None:
    """The nearest existing ancestor-or-self of ``path`` that is not a folder."""
    for p in (path, *path.parents):
        try:
            st = os.stat(p)
        except OSError:
            continue
        return None if stat.S_ISDIR(st.st_mode) else p
    return None


def fs_fault(exc: OSError, root: Path, path: Path | None = None) -> str:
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


def fs_build_error(exc: OSError, root: Path, path: Path | None = None) -> BuildError:
    text = fs_fault(exc, root, path)
    if "file size limit" in text:
        fix = "raise the file size limit (ulimit -f unlimited), or set CHAINSYM_GENERATED"
    elif "is a file" in text:
        fix = "set CHAINSYM_GENERATED to a folder (or unset it for generated/)"
    else:
        fix = "set CHAINSYM_GENERATED to a writable folder with free space"
    return BuildError(text, fix)


def write_limit(tmp: Path) -> BuildError | None:
    """A BuildError when a file of the build reached the file size limit or the disk is
    full: CasADi's code generator and serialiser do not report failing writes, so a
    truncated file is recognised by its size."""
    soft, _ = resource.getrlimit(resource.RLIMIT_FSIZE)
    try:
        files = [f for f in tmp.iterdir() if is_regular(f)]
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
