"""Results of a run: trajectory.npz, summary.json and plots, written atomically.

Everything is written into a temporary sibling folder and renamed into place, so a results
folder is either the previous complete one or the new one, never half-written. A failed
write removes the temporary folder and keeps the previous results; two runs writing the same
folder at once both succeed, the last rename wins and nothing is left behind.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import OutputError

#: rename errors that mean "the destination exists (and is not empty)"
_EXISTS = (errno.ENOTEMPTY, errno.EEXIST)


def write_results(out_dir: Path, data: dict[str, np.ndarray], summary: dict,
                  plots: Callable[[Path], list] | None = None) -> Path:
    out_dir = Path(out_dir)
    parent = out_dir.parent
    tmp = parent / f".{out_dir.name}.tmp-{uuid.uuid4().hex[:8]}"
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
        with open(tmp / "trajectory.npz", "wb") as fh:
            np.savez_compressed(fh, **data)
        files = ["trajectory.npz", "summary.json"]
        if plots is not None:
            made = plots(tmp)
            files += [Path(p).name for p in made]
        summary = dict(summary, files=sorted(files))
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
        _move_into_place(tmp, out_dir)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot write results to {out_dir}: {_reason(out_dir, exc)}",
                          "choose a writable folder with --out, or free some space") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _reason(out_dir: Path, exc: OSError) -> str:
    """The OS's reason, or what is really wrong when a file stands where a folder should."""
    for place in (out_dir, *out_dir.parents):
        if place.exists() or place.is_symlink():
            if not place.is_dir():
                return f"{place} is a file, not a folder"
            break
    return exc.strerror or str(exc)


def _move_into_place(tmp: Path, out_dir: Path, attempts: int = 50) -> None:
    """Rename the finished folder ``tmp`` to ``out_dir``, replacing a previous one.

    The previous folder is first moved aside (and deleted once the new one is in place, or
    put back when the rename fails). A concurrent writer may put its own folder in place
    between two renames: then the rename reports that ``out_dir`` exists, and the loop moves
    that one aside in turn, so the last writer wins and no folder is left behind."""
    for _ in range(attempts):
        try:
            os.rename(tmp, out_dir)
            return
        except OSError as exc:
            if exc.errno not in _EXISTS or not out_dir.is_dir():
                raise
        trash = out_dir.with_name(f".{out_dir.name}.old-{uuid.uuid4().hex[:8]}")
        try:
            os.rename(out_dir, trash)
        except FileNotFoundError:
            continue                               # another writer moved it meanwhile
        try:
            os.rename(tmp, out_dir)
        except OSError as exc:
            if exc.errno in _EXISTS:               # another writer's folder came in first
                shutil.rmtree(trash, ignore_errors=True)
                continue
            if not _rename_quietly(trash, out_dir):   # keep the previous results
                shutil.rmtree(trash, ignore_errors=True)
            raise
        shutil.rmtree(trash, ignore_errors=True)
        return
    raise OSError(errno.EBUSY, "the results folder kept being replaced by other runs")


def _rename_quietly(src: Path, dst: Path) -> bool:
    try:
        os.rename(src, dst)
    except OSError:
        return False
    return True
