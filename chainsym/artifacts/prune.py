"""Removing what the current chainsym can never use from a cache root.

Only what chainsym provably wrote is removed, and only in a root marked by chainsym's
CACHEDIR.TAG: spec-named folders holding key-named entries, build leftovers and idle locks.
Symbolic links are never followed or removed; a build in progress (its lock held) is never
touched.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import stat
import uuid
from dataclasses import dataclass
from pathlib import Path

from ..errors import OutputError
from .documents import FOLDER as RECORDS, stale_records
from .faults import fs_fault
from .keys import builder, versions
from .manifest import FORMAT, checksums_match, read_signed
from .names import (KEY_RE, LOCK_RE, OLD_RE, OWN_FILES, SPEC_DIR_RE, TAG, TMP_RE, default_root,
                    is_real_dir, is_tagged)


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
    """True while a build holds the lock (a non-blocking attempt fails). A lock that cannot
    be opened (not a regular file, not readable) counts as held: its key is left alone."""
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)                      # closing releases a lock taken here
    return False


def _remove_idle_lock(lock_path: Path) -> None:
    """Remove a lock file no build holds: taken without waiting, checked to be still the
    file at its path, removed while held."""
    try:
        fd = os.open(lock_path, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        mine, now = os.fstat(fd), os.lstat(lock_path)
        if (mine.st_ino, mine.st_dev) == (now.st_ino, now.st_dev):
            os.unlink(lock_path)
    except OSError:
        pass
    finally:
        os.close(fd)


def _stale_reason(built: dict) -> str:
    changed = [f"{k} {built.get(k)} -> {v}" for k, v in versions().items()
               if built.get(k) != v]
    return ("built by " + ", ".join(changed)) if changed else \
        "built by an earlier state of chainsym's code (same versions)"


def _looks_own(path: Path) -> str | None:
    """None when the real folder ``path`` holds only regular files with names chainsym
    writes into an entry or a build folder (or nothing), else why it does not."""
    try:
        with os.scandir(path) as it:
            for e in it:
                if e.is_symlink():
                    return f"holds a symbolic link ({e.name})"
                if not e.is_file(follow_symlinks=False):
                    return f"holds a folder or special file ({e.name})"
                if e.name not in OWN_FILES:
                    return f"holds a file chainsym does not write ({e.name})"
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    return None


def _classify(entry: Path, current: str) -> tuple[str, str, str | None]:
    """(kind, key12, why) of one name in a spec folder: kind is "lock", "remove" (why is
    the reason), "keep" (a chainsym entry in use, why None) or "foreign" (not chainsym's or
    not provably so, why says which)."""
    name = entry.name
    try:
        st = os.lstat(entry)
    except OSError:
        return "keep", "", None           # gone meanwhile
    is_dir, is_link = stat.S_ISDIR(st.st_mode), stat.S_ISLNK(st.st_mode)
    m = LOCK_RE.fullmatch(name)
    if m:
        return ("lock", m.group(1), None) if stat.S_ISREG(st.st_mode) else \
            ("foreign", m.group(1), "a lock name, but not a regular file")
    m = TMP_RE.fullmatch(name) or OLD_RE.fullmatch(name)
    key12 = m.group(1) if m else (name if KEY_RE.fullmatch(name) else None)
    if key12 is None:
        return "foreign", "", "not a name chainsym writes"
    if is_link:
        return "foreign", key12, "a symbolic link (never followed)"
    if not is_dir:
        return "foreign", key12, "not a folder"
    if m:
        why = _looks_own(entry)
        if why:
            return "foreign", key12, why
        return "remove", key12, ("left by an interrupted or failed build"
                                 if name.startswith(".tmp-") else "replaced entry")
    man = read_signed(entry)
    if man is None or man.get("format") != FORMAT:
        why = _looks_own(entry)
        if why:
            return "foreign", key12, f"no valid manifest and {why}"
        return "remove", key12, "no valid manifest"
    if man.get("builder") != current:
        return "remove", key12, _stale_reason(man.get("versions") or {})
    if str(man.get("key", ""))[:12] != name:
        return "remove", key12, "its manifest is of another key (it can never be hit here)"
    if not checksums_match(entry, man.get("artifacts")):
        return "remove", key12, "damaged (its files do not match their checksums)"
    return "keep", key12, None


def _prune_error(exc: OSError, root: Path, path: Path) -> OutputError:
    text = fs_fault(exc, root, path)
    if text.startswith("cannot write"):
        text = f"cannot remove {path}: {exc.strerror or exc}"
    return OutputError(text, "prune a writable cache root (--root), or remount it read-write")


def prune(root: Path | None = None, dry_run: bool = False,
          kept: list | None = None) -> list[Pruned]:
    """Remove what the current chainsym can never use from a cache root: entries made by
    another chainsym/SymPy/CasADi version or code (their key can never be computed again),
    entries whose manifest is missing or does not match its digest or whose files do not
    match their checksums, and leftovers of interrupted or failed builds (.tmp-*, .old-*)
    and their idle locks. Entries of other compilers or flags are kept (switching CC back
    hits them). A build in progress (its lock held) is never touched.

    Only what chainsym provably wrote is removed: the root must hold chainsym's CACHEDIR.TAG
    (else OutputError); only folders named like a spec and, inside them, names of the
    forms chainsym writes (a 12-hex-digit key, .tmp-<key>-<pid>-<hex6>, .old-<key>-<hex6>,
    .lock-<key>) are looked at; a folder without a valid manifest is removed only when it
    holds nothing but files named as chainsym names them. Symbolic links are never
    followed or removed. Everything else is kept, and appended to ``kept`` as (path, why)
    when a list is given."""
    root = default_root() if root is None else Path(root)
    kept = [] if kept is None else kept
    if not os.path.lexists(root):
        return []
    if not os.path.isdir(root):
        raise OutputError(f"{root} is a file, not a folder",
                          "give the cache root with --root or CHAINSYM_GENERATED")
    if not is_tagged(root):
        raise OutputError(f"{root} is not a chainsym cache root (it has no CACHEDIR.TAG "
                          "written by chainsym); nothing removed",
                          "give the cache root with --root; a root made by an earlier "
                          "chainsym is marked by running chainsym generate with it once")
    current = builder()
    out: list[Pruned] = []
    try:
        names = sorted(os.listdir(root))
    except OSError as exc:
        raise _prune_error(exc, root, root) from exc
    for name in names:
        spec_dir = root / name
        if name == TAG:
            continue
        if name == RECORDS and is_real_dir(spec_dir):
            for path in stale_records(root, current):      # generate's records of spec files
                out.append(Pruned(path, "a record of another chainsym, SymPy, CasADi or code",
                                  path.lstat().st_size))
                if not dry_run:
                    try:
                        os.unlink(path)
                    except FileNotFoundError:
                        pass
                    except OSError as exc:
                        raise _prune_error(exc, root, path) from exc
            continue
        if not SPEC_DIR_RE.fullmatch(name) or not is_real_dir(spec_dir):
            kept.append((spec_dir, "not chainsym's (not a spec folder)"))
            continue
        out += _prune_spec_dir(root, spec_dir, current, dry_run, kept)
    return out


def _prune_spec_dir(root: Path, spec_dir: Path, current: str, dry_run: bool,
                    kept: list) -> list[Pruned]:
    """``prune`` inside one spec folder: its entries, leftovers and idle locks."""
    try:
        entries = sorted(os.listdir(spec_dir))
    except OSError as exc:
        kept.append((spec_dir, f"cannot be read ({exc.strerror or exc})"))
        return []
    out: list[Pruned] = []
    locks = []
    remaining = set()
    for ename in entries:
        entry = spec_dir / ename
        kind, key12, why = _classify(entry, current)
        if kind == "lock":
            locks.append((entry, key12))
            continue
        if key12:
            remaining.add(key12)
        if kind == "foreign":
            kept.append((entry, f"not chainsym's: {why}"))
            continue
        if kind == "keep" or _busy(spec_dir / f".lock-{key12}"):
            continue
        out.append(Pruned(entry, why, _size(entry)))
        if dry_run:
            continue
        _remove_entry(root, spec_dir, entry, key12)
        if not (os.path.lexists(spec_dir / key12)
                or any(n.startswith((f".tmp-{key12}-", f".old-{key12}-"))
                       for n in os.listdir(spec_dir))):
            remaining.discard(key12)
    if not dry_run:
        for lock, key12 in locks:         # locks of keys that have nothing left
            if key12 not in remaining:
                _remove_idle_lock(lock)
        with contextlib.suppress(OSError):
            spec_dir.rmdir()              # only when it is empty
    return out


def _remove_entry(root: Path, spec_dir: Path, entry: Path, key12: str) -> None:
    """Remove one entry or leftover: an entry folder is first moved out of the way in one
    step (a reader sees it whole or not at all), then removed."""
    try:
        if KEY_RE.fullmatch(entry.name):
            trash = spec_dir / f".old-{key12}-{uuid.uuid4().hex[:6]}"
            os.rename(entry, trash)
        else:
            trash = entry
        shutil.rmtree(trash)
    except OSError as exc:
        raise _prune_error(exc, root, entry) from exc
