"""The results folder of a sweep: ``runs.csv`` (one row per run, appended with flush and
fsync as each run ends, so an interrupted sweep keeps what it finished), ``runs.parquet``
(where pyarrow is installed), ``sweep.json`` (the settings) and the plots.

The folder is marked as a sweep's (``.chainsym-sweep.json``: the spec's hash, the law and
the grid) before anything else is written; chainsym writes only into an empty folder or one
it marked, resumes only the same spec, law and grid, and holds a lock so that two sweeps
never write one folder. ``--resume`` keeps the complete rows and runs the others again.

Columns: ``run_id``, one per --set path (named by the path, values in YAML syntax),
``seed``, ``status`` (complete | incomplete | failed), ``reason``, then the summary's
numeric top-level entries under their summary.json names (``metric_names``).
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import json
import math
import os
from pathlib import Path
from typing import Any

from ..errors import OutputError
from ..fileio import atomic_write, held, replace_file

CSV = "runs.csv"
PARQUET = "runs.parquet"
SETTINGS = "sweep.json"
STATUSES = ("complete", "incomplete", "failed")
_NUMERIC = {"float", "int", "float | None", "int | None"}


def _entries(folder: Path) -> list[str]:
    """The names in ``folder`` (an unreadable folder counts as holding something)."""
    try:
        return os.listdir(folder)
    except OSError:
        return ["?"]


def metric_names() -> list[str]:
    """The Summary fields that are numbers (summary.json's top-level metrics)."""
    from ..runtime.summary import Summary
    return [f.name for f in dataclasses.fields(Summary)
            if str(f.type).replace("Optional[float]", "float | None") in _NUMERIC]


def columns(paths: list[str]) -> list[str]:
    return ["run_id", *paths, "seed", "status", "reason", *metric_names()]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def parse_cell(name: str, text: str, paths: list[str]) -> Any:
    """A CSV cell back as the table holds it: metrics and seed as numbers, the rest text."""
    if text == "":
        return None
    if name == "seed" or name in metric_names():
        try:
            v = float(text)
        except ValueError:
            return text
        return int(v) if v.is_integer() and "." not in text and "e" not in text.lower() \
            and math.isfinite(v) else v
    return text


MARKER = ".chainsym-sweep.json"
LOCK = ".chainsym-sweep.lock"
#: what identifies a sweep: a folder resumed by another spec, law or grid is refused
IDENTITY = ("spec_hash", "law", "grid")


def identity(spec_hash: str, law: str, paths: list[str], values: list[list[str]],
             seeds: list[int] | None) -> dict:
    """The identity a sweep folder's marker records (values as the table's YAML cells)."""
    return {"spec_hash": spec_hash, "law": law,
            "grid": {"set": {p: list(v) for p, v in zip(paths, values)}, "seeds": seeds}}


def _shown(path: Path) -> str:
    return os.fsencode(path).decode("utf-8", "backslashreplace")


class RunsFile:
    """runs.csv of one sweep, appended one row at a time.

    The folder is the sweep's alone: a new one is marked (``MARKER``, holding the sweep's
    identity) before anything else is written, and a folder is written only when it is
    empty or carries the marker. ``resume`` requires the marker's spec hash, law and grid
    to be this sweep's, and reads runs.csv (checking its header) before it changes a byte
    of it. A lock held until ``close`` keeps a second sweep out of the folder."""

    def __init__(self, folder: Path, paths: list[str], resume: bool,
                 ident: dict | None = None):
        self.folder = Path(folder)
        self.paths = paths
        self.cols = columns(paths)
        self.path = self.folder / CSV
        self.rows: list[dict] = []
        self._lock = None
        self._created = False
        ident = ident or {}
        where = _shown(self.folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise OutputError(f"cannot write the sweep to {where}: it is a file",
                              "give --out a folder")
        marked = (self.folder / MARKER).is_file()
        if self.folder.is_dir() and not marked and _entries(self.folder):
            raise OutputError(f"cannot write the sweep to {where}: it holds files chainsym "
                              "did not write as a sweep (no sweep marker)",
                              "give --out a new or empty folder")
        if marked and not resume:
            raise OutputError(f"{where} holds a sweep already",
                              "add --resume to finish it, or give --out a new folder")
        self._made_folder = not self.folder.exists()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot write the sweep to {where}: "
                              f"{exc.strerror or exc}", "choose a writable folder with --out") \
                from exc
        self._lock = held(self.folder / LOCK, OutputError(
            f"another chainsym sweep is writing to {where}",
            "wait for it to end, or give --out another folder"))
        try:
            if marked:
                self._check_identity(ident)
                self._read()
            else:
                self._created = True
                atomic_write(self.folder / MARKER, json.dumps(
                    {"format": "chainsym-sweep/1", **ident}, indent=2, sort_keys=True) + "\n",
                    "choose a writable folder with --out")
                self._write_text(",".join(self.cols) + "\n", mode="w")
        except BaseException:
            self.close()
            raise

    def discard_if_unused(self) -> None:
        """Remove the folder this RunsFile created when no row was written to it (a sweep
        that failed before its first run leaves nothing behind)."""
        if not self._created or self.rows:
            return
        self.close()
        for name in (CSV, MARKER):
            with contextlib.suppress(OSError):
                os.unlink(self.folder / name)
        if self._made_folder:
            with contextlib.suppress(OSError):
                self.folder.rmdir()              # only if nothing else came in

    def close(self) -> None:
        """Release the folder's lock (idempotent)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def _check_identity(self, ident: dict) -> None:
        where = _shown(self.folder / MARKER)
        try:
            mark = json.loads((self.folder / MARKER).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise OutputError(f"cannot read the sweep marker {where}: "
                              f"{getattr(exc, 'strerror', None) or exc}",
                              "give --out a new folder") from None
        if not isinstance(mark, dict):
            raise OutputError(f"{where} is not a sweep marker", "give --out a new folder")
        for key in IDENTITY:
            if key in ident and mark.get(key) != ident[key]:
                what = {"spec_hash": "another spec (or another version of this one)",
                        "law": f"the law {mark.get('law')!r}, not {ident['law']!r}",
                        "grid": "another grid of --set values or --seeds"}[key]
                raise OutputError(f"cannot resume the sweep in {_shown(self.folder)}: it was "
                                  f"written for {what}", "resume with the same spec, --law, "
                                  "--set and --seeds, or give --out a new folder")

    def _read(self) -> None:
        where = _shown(self.path)
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            raw = b""
        except OSError as exc:
            raise OutputError(f"cannot read {where}: {exc.strerror or exc}",
                              "give --out a new folder") from None
        whole = raw[:raw.rfind(b"\n") + 1]       # a row cut by a kill is dropped below
        try:
            text = whole.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise OutputError(f"{where} is not a runs table chainsym wrote (a byte that is "
                              f"not UTF-8 at {exc.start})", "give --out a new folder") from None
        reader = csv.reader(io.StringIO(text))
        header = next(reader, None)
        if header != self.cols:
            raise OutputError(f"{where} has other columns than this sweep "
                              f"({', '.join(header or [])[:120]})", "resume with the same "
                              "--set paths, or give --out a new folder")
        seen = set()
        for cells in reader:
            if len(cells) != len(self.cols):
                continue
            row = {c: parse_cell(c, v, self.paths) for c, v in zip(self.cols, cells)}
            if row["status"] == "complete" and row["run_id"] not in seen:
                seen.add(row["run_id"])
                self.rows.append(row)
        if not raw:
            self._write_text(",".join(self.cols) + "\n", mode="w")
        elif len(whole) != len(raw):             # validated: now the cut row may go
            with open(self.path, "r+b") as fh:
                fh.truncate(len(whole))
                fh.flush()
                os.fsync(fh.fileno())

    @property
    def done(self) -> set[str]:
        return {r["run_id"] for r in self.rows}

    def _write_text(self, text: str, mode: str = "a") -> None:
        try:
            with open(self.path, mode, newline="") as fh:
                fh.write(text)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise OutputError(f"cannot write {self.path}: {exc.strerror or exc}",
                              "choose a writable folder with --out, or free some space") \
                from exc

    def append(self, row: dict) -> None:
        """Write ``row`` as one line (one write, flushed and fsynced)."""
        if row["run_id"] in self.done:
            return
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_cell(row.get(c)) for c in self.cols])
        self._write_text(buf.getvalue())
        self.rows.append({c: row.get(c) for c in self.cols})


def as_columns(rows: list[dict]) -> dict[str, list]:
    """A sweep's rows as columns.

    Parameters
    ----------
    rows : list of dict
        The table :func:`chainsym.sweep` returns.

    Returns
    -------
    dict of str to list
        ``{column: [value per row]}``, columns in order of first appearance; a row without
        a column gives None there.

    Examples
    --------
    >>> import chainsym
    >>> chainsym.as_columns([{"controller.eps": 0.3, "status": "ok"},
    ...                      {"controller.eps": 0.5, "status": "failed"}])
    {'controller.eps': [0.3, 0.5], 'status': ['ok', 'failed']}
    """
    names: list[str] = []
    for r in rows:
        names += [k for k in r if k not in names]
    return {k: [r.get(k) for r in rows] for k in names}


def write_parquet(folder: Path, rows: list[dict], cols: list[str]) -> Path | None:
    """runs.parquet beside runs.csv, or None when pyarrow is not installed."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return None
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    out = Path(folder) / PARQUET
    try:
        replace_file(out, lambda fh: pq.write_table(table, fh))
    except OSError as exc:
        raise OutputError(f"cannot write {_shown(out)}: {exc.strerror or exc}",
                          "choose a writable folder with --out, or free some space") from exc
    return out


def write_json(path: Path, doc: dict) -> None:
    atomic_write(path, json.dumps(doc, indent=2, sort_keys=True) + "\n",
                 "choose a writable folder with --out, or free some space")
