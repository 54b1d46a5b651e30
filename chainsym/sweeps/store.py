"""The results folder of a sweep: ``runs.csv`` (one row per run, appended with flush and
fsync as each run ends, so an interrupted sweep keeps what it finished), ``runs.parquet``
(where pyarrow is installed), ``sweep.json`` (the settings) and the plots.

Columns: ``run_id``, one per --set path (named by the path, values in YAML syntax),
``seed``, ``status`` (complete | incomplete | failed), ``reason``, then the summary's
numeric top-level entries under their summary.json names (``metric_names``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
from pathlib import Path
from typing import Any

from ..errors import OutputError

CSV = "runs.csv"
PARQUET = "runs.parquet"
SETTINGS = "sweep.json"
STATUSES = ("complete", "incomplete", "failed")
_OWN = {CSV, PARQUET, SETTINGS, "heatmap.png", "errors.png", "failures.txt"}
_NUMERIC = {"float", "int", "float | None", "int | None"}


def metric_names() -> list[str]:
    """The Summary fields that are numbers (summary.json's top-level metrics)."""
    from ..report.summary import Summary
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


class RunsFile:
    """runs.csv of one sweep, appended one row at a time."""

    def __init__(self, folder: Path, paths: list[str], resume: bool):
        self.folder = Path(folder)
        self.paths = paths
        self.cols = columns(paths)
        self.path = self.folder / CSV
        self.rows: list[dict] = []
        if self.folder.is_dir() and not self.path.exists() and any(
                n not in _OWN for n in os.listdir(self.folder)):
            raise OutputError(f"cannot write the sweep to {self.folder}: it exists and holds "
                              "no sweep (no runs.csv)", "give --out a new folder or a sweep's")
        if self.folder.exists() and not self.folder.is_dir():
            raise OutputError(f"cannot write the sweep to {self.folder}: it is a file",
                              "give --out a folder")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot write the sweep to {self.folder}: "
                              f"{exc.strerror or exc}", "choose a writable folder with --out") \
                from exc
        exists = self.path.exists()
        if exists and not resume:
            raise OutputError(f"{self.path} exists: a sweep was written to {self.folder}",
                              "add --resume to finish it, or give --out a new folder")
        if exists:
            self._read()
        else:
            self._write_text(",".join(self.cols) + "\n", mode="w")

    def _read(self) -> None:
        raw = self.path.read_bytes()
        if raw and not raw.endswith(b"\n"):          # a row cut by a kill: drop it
            raw = raw[:raw.rfind(b"\n") + 1]
            with open(self.path, "r+b") as fh:
                fh.truncate(len(raw))
                fh.flush()
                os.fsync(fh.fileno())
        reader = csv.reader(io.StringIO(raw.decode()))
        header = next(reader, None)
        if header != self.cols:
            raise OutputError(f"{self.path} has other columns than this sweep "
                              f"({', '.join(header or [])[:120]})", "resume with the same "
                              "--set paths, or give --out a new folder")
        seen = set()
        for cells in reader:
            if len(cells) != len(self.cols):
                continue
            row = {c: parse_cell(c, v, self.paths) for c, v in zip(self.cols, cells)}
            if row["run_id"] not in seen:
                seen.add(row["run_id"])
                self.rows.append(row)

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
    """The table as {column: [values...]} (e.g. for ``pandas.DataFrame(as_columns(t))``)."""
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
    tmp = out.with_name(f".{PARQUET}.tmp-{os.getpid()}")
    pq.write_table(table, tmp)
    os.replace(tmp, out)
    return out


def write_json(path: Path, doc: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}",
                          "choose a writable folder with --out") from exc
