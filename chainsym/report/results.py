"""Results of a run: trajectory.npz, summary.json and plots, written atomically.

Everything is written into a temporary sibling folder and moved into place, so a results
folder is either the previous complete one or the new one, never half-written. A previous
results folder is swapped with the new one in one step (``renameat2(RENAME_EXCHANGE)`` where
the C library has it; otherwise it is moved aside first) and then removed. A failed write
removes the temporary folder and keeps the previous results; two runs writing the same
folder at once both succeed, the last one wins and nothing is left behind.

chainsym replaces only what it can show it wrote: a folder holding its marker file
``.chainsym-results`` (written into every results folder), a folder whose summary.json is
a chainsym run's (folders written before the marker existed), or an empty folder. Anything
else at ``--out`` (a project folder, a file, a symbolic link, the current folder or one of
its parents) is refused with an OutputError and nothing is written.

Temporary folders are named ``.NAME.tmp-PID-XXXXXXXX`` and set-aside previous folders
``.NAME.old-PID-XXXXXXXX`` (NAME is shortened with a hash when it is long, so that every name
fits in 255 bytes). A writer killed with SIGKILL can leave them behind; the next write into
the same parent removes those whose writer is dead, and when the results folder itself is
missing but a finished leftover exists (a set-aside previous folder, or a new one that was
complete but not yet renamed), the newest is put back first: a finished run is never
deleted unless a newer one has replaced it. SIGINT and SIGTERM arriving during the
write are held until the folder is in place (see ``chainsym.runtime.signals``).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Callable

import numpy as np

from ..version import __version__
from ..errors import OutputError
from ..fileio import (LEFTOVER_RE, alive, file_sha256, publish_dir, rename_quietly,
                      temp_folder, temp_prefix)
from ..runtime.signals import SignalLatch
from ..runtime.summary import AGENTS_FILE, Summary


#: recorded data of more bytes is written to trajectory.npz without compression
STORE_LIMIT = 64 * 1024 ** 2
#: the marker file of a results folder
MARKER = ".chainsym-results"
#: keys of a chainsym run's summary.json (recognises results written before the marker)
SUMMARY_KEYS = ("spec_hash", "law", "complete")
_REFUSE_HINT = ("give --out a new folder, or an existing chainsym results folder; move that "
                "one away yourself if it should be replaced")


def write_results(out_dir: Path, data: dict[str, np.ndarray], summary: Summary | dict,
                  plots: Callable[[Path], list] | None = None,
                  agents: dict[str, np.ndarray] | None = None) -> Path:
    """Write trajectory.npz, summary.json (``summary.to_dict()`` for a Summary, else the
    document given, plus ``files``), agents.npz (a large team's per-agent figures:
    ``agents``, or the Summary's ``agent_arrays()``), the plots ``plots(folder)`` makes and
    the marker file into ``out_dir``, replacing it only as a whole."""
    if isinstance(summary, Summary):
        agents = summary.agent_arrays() if agents is None else agents
    doc = summary.to_dict() if isinstance(summary, Summary) else dict(summary)
    out_dir = Path(out_dir)
    with SignalLatch():
        clean_leftovers(out_dir)
        check_destination(out_dir)
        with temp_folder(out_dir, lambda exc: _write_error(out_dir, exc), parents=True) as tmp:
            try:
                _fill(tmp, data, doc, plots, agents)
                publish_dir(tmp, out_dir, is_results_folder, _refusal)
            except MemoryError:
                raise OutputError(f"cannot write results to {out_dir}: not enough memory "
                                  "for the plots or the compressed trajectory", "run with "
                                  "--no-plots, or raise --record-every") from None
    return out_dir


def _fill(tmp: Path, data: dict[str, np.ndarray], doc: dict,
          plots: Callable[[Path], list] | None, agents: dict[str, np.ndarray] | None) -> None:
    """Write the files of a results folder into ``tmp`` (summary.json last but the marker,
    naming them and the trajectory's checksum)."""
    with open(tmp / "trajectory.npz", "wb") as fh:
        # float samples hardly compress: a large record is stored as it is
        save = (np.savez if sum(np.asarray(v).nbytes for v in data.values())
                > STORE_LIMIT else np.savez_compressed)
        save(fh, **data)
    # what ties summary.json to this trajectory (chainsym animate checks it)
    doc["trajectory_sha256"] = file_sha256(tmp / "trajectory.npz")
    files = ["trajectory.npz", "summary.json", MARKER]
    if agents is not None:
        with open(tmp / AGENTS_FILE, "wb") as fh:
            np.savez(fh, **agents)
        files.append(AGENTS_FILE)
    if plots is not None:
        made = plots(tmp)
        files += [Path(p).name for p in made]
    doc["files"] = sorted(files)
    (tmp / "summary.json").write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
    (tmp / MARKER).write_text(f"results of a chainsym {__version__} run; chainsym "
                              "simulate may replace this folder\n")


def _write_error(out_dir: Path, exc: OSError) -> OutputError:
    """The OutputError of a results folder that cannot be written."""
    return OutputError(f"cannot write results to {out_dir}: {_reason(out_dir, exc)}",
                       "choose a writable folder with --out, or free some space")


# ---- what may be replaced ---------------------------------------------------------------
def is_results_folder(path: Path) -> bool:
    """True for a real folder chainsym may replace: empty, holding the marker file, or
    holding a chainsym run's summary.json."""
    path = Path(path)
    if path.is_symlink() or not path.is_dir():
        return False
    try:
        names = os.listdir(path)
    except OSError:
        return False
    if not names:
        return True
    marker = path / MARKER
    if MARKER in names and marker.is_file() and not marker.is_symlink():
        return True
    summary = path / "summary.json"
    if "summary.json" not in names or summary.is_symlink() or not summary.is_file():
        return False
    try:
        if summary.stat().st_size > 64 * 1024 ** 2:
            return False
        doc = json.loads(summary.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    return isinstance(doc, dict) and all(k in doc for k in SUMMARY_KEYS)


def check_destination(out_dir: Path) -> None:
    """Refuse (OutputError) an ``out_dir`` that a results folder may not replace."""
    out_dir = Path(out_dir)
    try:
        here = Path.cwd().resolve()
        target = out_dir.resolve()
    except (OSError, RuntimeError):
        here = target = None
    if target is not None and (target == here or target in here.parents):
        raise OutputError(f"cannot write results to {out_dir}: it is the current folder or "
                          "one of its parents", "give --out a folder of its own, e.g. "
                          "--out results/run1")
    if out_dir.is_symlink():
        raise OutputError(f"cannot write results to {out_dir}: {out_dir} is a symbolic link, "
                          "not a chainsym results folder", _REFUSE_HINT)
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise OutputError(f"cannot write results to {out_dir}: {out_dir} is a file, not a "
                          "folder", "choose a writable folder with --out")
    if not is_results_folder(out_dir):
        raise OutputError(f"cannot write results to {out_dir}: {out_dir} exists and is not a "
                          f"chainsym results folder ({_contents(out_dir)})", _REFUSE_HINT)


def _contents(path: Path) -> str:
    try:
        names = sorted(os.listdir(path))
    except OSError as exc:
        return exc.strerror or "unreadable"
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return f"it holds {shown}"


def _reason(out_dir: Path, exc: OSError) -> str:
    """The OS's reason, or what is really wrong when a file stands where a folder should."""
    for place in (out_dir, *out_dir.parents):
        if place.exists() or place.is_symlink():
            if not place.is_dir():
                return f"{place} is a file, not a folder"
            break
    return exc.strerror or str(exc)


# ---- temporary names and what killed writers leave ------------------------------------------
def clean_leftovers(out_dir: Path) -> list[Path]:
    """Remove what writers killed in the middle left in ``out_dir``'s parent; returns the
    folders removed.

    A leftover is finished when it is a set-aside previous results folder or a temporary
    folder that already holds its marker (written last). When ``out_dir`` is missing, the
    newest finished leftover of it is put back first; the others are removed once ``out_dir``
    is a results folder. A finished leftover of another results folder is removed only when
    that folder exists; an unfinished one always."""
    out_dir = Path(out_dir)
    parent = out_dir.parent
    try:
        names = os.listdir(parent)
    except OSError:
        return []
    own = temp_prefix(out_dir.name)
    removed, mine = [], []
    for name in names:
        m = LEFTOVER_RE.match(name)
        if not m or alive(int(m["pid"])):
            continue
        path = parent / name
        if path.is_symlink() or not path.is_dir():
            continue
        finished = (is_results_folder(path) if m["kind"] == "old" else
                    (path / MARKER).is_file() and not (path / MARKER).is_symlink())
        if m["prefix"] == own:
            mine.append((path, finished))
        elif not finished or is_results_folder(parent / m["prefix"][1:]):
            removed.append(path)
    if not out_dir.exists() and not out_dir.is_symlink():
        finished = [p for p, done in mine if done]
        if finished:
            newest = max(finished, key=lambda p: p.stat().st_mtime_ns)
            if rename_quietly(newest, out_dir):
                mine = [(p, done) for p, done in mine if p != newest]
    if is_results_folder(out_dir):
        removed += [p for p, _ in mine]
    else:
        removed += [p for p, done in mine if not done]
    for path in removed:
        shutil.rmtree(path, ignore_errors=True)
    return removed




def _refusal(out_dir: Path) -> OutputError:
    return OutputError(f"cannot write results to {out_dir}: {out_dir} exists and is not a "
                       f"chainsym results folder ({_contents(out_dir)})", _REFUSE_HINT)
