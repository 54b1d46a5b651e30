"""Running a sweep on Dask: the artifact is built once on the client (one per distinct
model among the combinations), packed as bytes and scattered to the workers; each run is
a task that installs the artifact into the worker's own cache root (ship.install), runs
the spec and returns one row. Tasks are retried (``RETRIES``) and a task whose worker died
is rescheduled by Dask on another worker, so the table is complete. Rows are appended to
runs.csv as the runs end (store.RunsFile); ``resume`` skips the run ids already there.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..errors import ChainsymError, OutputError, SpecError

#: retries of one run's task (Dask also reschedules the tasks of a worker that died)
RETRIES = 3


def run_task(spec, law: str, backend: str, spec_name: str, key: str, blob: bytes) -> dict:
    """On a worker: the status, reason and metrics of one run (never raises for a run that
    fails: a chainsym error is a 'failed' row with its message)."""
    from ..pipeline import simulate
    from .ship import install
    from .store import metric_names
    try:
        art = install(spec_name, key, blob)
        res = simulate(spec, law=law, backend=backend, artifact=art)
    except ChainsymError as exc:
        return {"status": "failed", "reason": f"{exc.kind}: {exc}"}
    row = {k: getattr(res.summary, k) for k in metric_names()}
    if res.complete:
        row.update(status="complete", reason=None)
    else:
        row.update(status="incomplete" if res.stop.kind.signal else "failed",
                   reason=res.reason)
    return row


def _client(client, workers: int | None):
    """(client, owned): the given client, or a LocalCluster of ``workers`` processes."""
    if client is not None:
        return client, False
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError as exc:
        raise SpecError("client", "Dask is not installed", "pip install "
                        "'dask[distributed]'") from exc
    n = workers or max(1, len(os.sched_getaffinity(0)))
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=50)
    return Client(cluster), True


def sweep(spec, values: Mapping[str, Sequence[Any]], seeds=None, client=None,
          law: str | None = None, out=None, backend: str = "compiled",
          resume: bool = False, workers: int | None = None, progress: bool = False,
          settings: dict | None = None) -> list[dict]:
    """Run ``spec`` for every combination of ``values`` ({dotted path: [values]}) and
    seed (``seeds``: N for 0..N-1, "A..B", or a list; see chainsym.sweeps.grid for what a
    seed changes) on Dask (``client``, or a LocalCluster of ``workers`` processes), and
    return the table: a list of row dicts in grid order (``chainsym.sweeps.as_columns``
    turns it into columns). With ``out`` the rows go to out/runs.csv as runs end (plus
    sweep.json, plots and runs.parquet where pyarrow is installed); ``resume`` keeps the
    rows already there and runs only the others. Every combination is validated first
    (SpecError naming it); a run that fails is a row with status 'failed' and its reason."""
    from ..model.vocabulary import require_law
    from ..pipeline import _backend
    from .grid import combinations, parse_seeds, yaml_text
    from .store import RunsFile, identity
    if not hasattr(spec, "with_values"):
        raise SpecError("spec", f"expected a Spec, got {type(spec).__name__}",
                        "pass chainsym.load_spec(...)")
    if not isinstance(values, Mapping):
        raise SpecError("values", "expected {dotted path: [values]}",
                        "pass e.g. {'controller.eps': [0.3, 0.5]}")
    law = require_law(spec.form, spec.controller.law if law is None else law, "law",
                      getattr(spec.model, "dynamics_given", True))
    _backend(backend, False)
    seed_list = parse_seeds(seeds)
    runs = combinations(spec, values, seed_list)
    paths = list(values)
    ident = identity(spec.hash, law, paths, [[yaml_text(v) for v in values[p]] for p in paths],
                     seed_list)
    store = RunsFile(Path(out), paths, resume, ident) if out is not None else None
    try:
        return _run_grid(spec, values, runs, paths, seed_list, store, client, law, backend,
                         workers, progress, settings)
    finally:
        if store:
            store.close()


def _run_grid(spec, values, runs, paths, seed_list, store, client, law, backend, workers,
              progress, settings) -> list[dict]:
    from ..pipeline import build
    from .grid import yaml_text
    from .ship import pack
    from .store import SETTINGS, columns, write_json, write_parquet
    done = store.done if store else set()
    todo = [r for r in runs if r.run_id not in done]
    # one artifact per distinct model, built here before any task starts
    arts: dict[str, Any] = {}
    blobs: dict[str, bytes] = {}
    for r in todo:
        if r.spec.model_hash() not in arts:
            art = build(r.spec, backend=backend)
            arts[r.spec.model_hash()] = art
            blobs[art.manifest.key] = pack(art)
    if store:
        write_json(store.folder / SETTINGS, {
            **(settings or {}), "spec_name": spec.name, "spec_hash": spec.hash, "law": law,
            "backend": backend, "set": {p: [yaml_text(v) for v in values[p]] for p in paths},
            "seeds": seed_list, "runs": len(runs), "columns": columns(paths),
            "artifacts": sorted(str(a.path) for a in arts.values())})
    rows: dict[str, dict] = {}
    if todo:
        cl, owned = _client(client, workers)
        try:
            _submit_all(cl, todo, law, backend, arts, blobs, store, rows, progress,
                        len(runs), len(runs) - len(todo))
        finally:
            if owned:
                cluster = cl.cluster
                cl.close()
                cluster.close()
    table = []
    kept = {r["run_id"]: r for r in store.rows} if store else {}
    for r in runs:
        row = rows.get(r.run_id) or kept.get(r.run_id)
        if row is not None:
            table.append({c: row.get(c) for c in columns(paths)})
    if store:
        write_parquet(store.folder, store.rows, store.cols)
        from .plots import write_plots
        write_plots(store.folder, table, paths, seed_list)
    return table


def _row(run, result: dict) -> dict:
    from .grid import yaml_text
    row = {"run_id": run.run_id, **{p: yaml_text(v) for p, v in run.values},
           "seed": run.seed}
    row.update(result)
    return row


def _submit_all(cl, todo, law, backend, arts, blobs, store, rows, progress, total, skipped):
    from dask.distributed import as_completed
    from tqdm import tqdm
    scattered = {k: cl.scatter(b, broadcast=True, hash=False) for k, b in blobs.items()}
    by_key = {}
    for r in todo:
        art = arts[r.spec.model_hash()]
        fut = cl.submit(run_task, r.spec, law, backend, r.spec.name,
                        art.manifest.key, scattered[art.manifest.key], pure=False,
                        retries=RETRIES, key=f"chainsym-run-{r.run_id}-{os.getpid()}-"
                                             f"{time.time_ns()}")
        by_key[fut.key] = (r, fut)
    bar = tqdm(total=total, initial=skipped, unit="run", disable=not progress,
               file=sys.stderr, dynamic_ncols=True)
    try:
        for fut in as_completed([f for _, f in by_key.values()]):
            run = by_key[fut.key][0]
            try:
                result = fut.result()
            except Exception as exc:       # e.g. KilledWorker after the allowed failures
                result = {"status": "failed",
                          "reason": f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"
                          if str(exc) else type(exc).__name__}
            row = _row(run, result)
            rows[run.run_id] = row
            if store:
                store.append(row)
            bar.update(1)
    finally:
        bar.close()
        for _, f in by_key.values():
            f.cancel()
