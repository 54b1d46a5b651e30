"""What the commands share: loading the spec named on the command line, plain-text tables,
and writing a file named by -o without replacing anything but a regular file."""

from __future__ import annotations

import os
from pathlib import Path

from .. import fileio
from ..errors import OutputError, SpecError


def load(path: str, flags: dict | None = None):
    """The validated spec at ``path``, or the bundled spec of that name when no such file
    exists (SpecError naming SPEC and listing the bundled specs otherwise).

    ``flags`` ({dotted path: (flag, value)}, e.g. the run's --t-final): when the file alone
    is refused under simulation (a run too long or too large to record), it is read again
    with the flags' values, which may bring it within the limits; an error of one of those
    fields then names the flag."""
    from ..specfile import load_spec
    from ..specfile.bundled import resolve
    source = resolve(path)
    given = {k: v for k, v in (flags or {}).items() if v[1] is not None}
    try:
        return load_spec(source)
    except SpecError as exc:
        if not given or not exc.path.startswith("simulation"):
            raise
    try:
        return load_spec(source, {k: value for k, (_, value) in given.items()})
    except SpecError as exc:
        flag = next((f for k, (f, _) in given.items() if exc.path == k), None)
        if flag is None:
            raise
        raise SpecError(flag, exc.message, exc.hint) from None


def table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*["-" * w for w in widths])]
    lines += [fmt.format(*[str(c) for c in r]) for r in rows]
    return "\n".join(lines)


def atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place.

    Only a regular file is ever replaced, or a new one created. A symbolic link to a regular
    file is kept and its target is replaced (the link is the user's, the file is what -o
    names); a device, FIFO, socket, folder, or a link to one of them or to nothing, is
    refused with an OutputError and left as it was."""
    target = write_target(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}",
                          "choose a writable location with -o") from exc
    fileio.atomic_write(target, text, "choose a writable location with -o")


def write_target(path: Path) -> Path:
    """The file that writing ``path`` replaces (a link's target), or OutputError when that
    is not a regular file or a new one."""
    target = path
    kind = _special_kind(path)
    if kind is None and path.is_symlink():
        target = Path(os.path.realpath(path))
        kind = _special_kind(target) if target.exists() else "a symbolic link to nothing"
    if kind is not None:
        raise OutputError(f"cannot write {path}: it is {kind}, not a regular file",
                          "give -o a new file or a regular file to replace")
    return target


def _special_kind(path: Path) -> str | None:
    """What stands at ``path`` when it is neither missing, a regular file nor a link."""
    import stat
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return None
