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

#: a grid of this many runs says how long its validation takes before it starts
ESTIMATE_FROM = 500
#: seconds one combination's validation takes (measured: ~12 ms on one core)
VALIDATE_S = 0.012
#: retries of one run's task (Dask also reschedules the tasks of a worker that died)
RETRIES = 3


def run_task(spec, law: str, backend: str, spec_name: str, key: str, blob: bytes) -> dict:
    """On a worker: the status, reason and metrics of one run (never raises for a run that
    fails: a chainsym error is a 'failed' row with its message)."""
    from ..pipeline import simulate
    from .ship import install
    from .store import metric_names
    import warnings
    try:
        art = install(spec_name, key, blob)
        with warnings.catch_warnings():    # a row keeps its reason; workers print nothing
            warnings.simplefilter("ignore")
            res = simulate(spec, law=law, backend=backend, artifact=art,
                           allow_incomplete=True)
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
    try:
        os.getcwd()
    except FileNotFoundError:
        raise OutputError("the current folder no longer exists (Dask's local workers start "
                          "in it)", "cd to an existing folder and run the sweep again") from None
    n = workers or max(1, len(os.sched_getaffinity(0)))
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=50)
    # ":0": any free port, quietly (None still asks for 8787 and warns when it is taken)
    return Client(cluster), True


def _script_call() -> tuple[str, int, str] | None:
    """(file, line, module name) of the top-level statement of the running script that led
    to this call, or None outside a script (an interactive session, a notebook, -c)."""
    import inspect
    main = sys.modules.get("__main__")
    name = getattr(getattr(main, "__spec__", None), "name", None) or ""
    if name == "__main__" or name.endswith(".__main__"):
        return None          # python -m package: worker processes do not run it again
    frame = inspect.currentframe()
    found = None
    while frame is not None:
        g = frame.f_globals
        if frame.f_code.co_name == "<module>" and g.get("__name__") in ("__main__",
                                                                         "__mp_main__") \
                and isinstance(g.get("__file__"), str):
            found = (g["__file__"], frame.f_lineno, g["__name__"])
        frame = frame.f_back
    return found


def _guarded(file: str, line: int) -> bool:
    """Whether ``line`` of the script ``file`` lies inside an ``if __name__ ==
    "__main__":`` block (True when the file cannot be read: give it the benefit)."""
    import ast
    try:
        tree = ast.parse(Path(file).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return True
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and isinstance(node.test, ast.Compare):
            names = [node.test.left, *node.test.comparators]
            texts = {getattr(n, "id", None) for n in names} | \
                {getattr(n, "value", None) for n in names}
            if {"__name__", "__main__"} <= texts:
                first, last = node.body[0].lineno, max(getattr(n, "end_lineno", n.lineno)
                                                       for n in node.body)
                if first <= line <= last:
                    return True
    return False


def _require_main_guard() -> None:
    """SpecError (one line when uncaught) for a sweep started at the top level of a script
    without ``if __name__ == "__main__":``: Dask's worker processes import the script again
    and would start sweeps of their own ("Nanny failed to start")."""
    call = _script_call()
    if call is None:
        return
    file, line, name = call
    if name == "__main__" and _guarded(file, line):
        return
    err = SpecError("client", f"chainsym.sweep starts worker processes, which import "
                    f"{Path(file).name} again: the call at line {line} is not under "
                    "if __name__ == \"__main__\":",
                    f"move the sweep (line {line} of {Path(file).name}) and what it needs "
                    "under if __name__ == \"__main__\":, or pass client= a running "
                    "dask.distributed.Client")
    _one_line_if_uncaught(SpecError)
    raise err


def _one_line_if_uncaught(kind: type) -> None:
    """Print an uncaught ``kind`` error as chainsym's one line (as the command line does),
    not as a traceback; every other exception goes to the hook there was."""
    previous = sys.excepthook

    def hook(tp, value, tb):
        if isinstance(value, kind):
            print(f"chainsym: {value.kind}: {value}", file=sys.stderr)
        else:
            previous(tp, value, tb)
    sys.excepthook = hook


def sweep(spec, values: Mapping[str, Sequence[Any]], seeds=None, client=None,
          law: str | None = None, out=None, backend: str = "compiled",
          resume: bool = False, workers: int | None = None, progress: bool = False,
          settings: dict | None = None, scheduler: str | None = None,
          allow_unused: bool = False) -> list[dict]:
    """Run ``spec`` for every combination of ``values`` and seed, on Dask.

    Parameters
    ----------
    spec : Spec
        The spec the runs start from.
    values : mapping of str to sequence
        ``{dotted path: [values]}`` (docs/spec.md, "Dotted paths"); the grid is their
        product, in the order given.
    seeds : int, str or sequence of int, optional
        N for seeds 0..N-1, ``"A..B"`` (inclusive) or a list; a seed sets
        ``team.initial.seed`` of a counted team, or offsets a listed team's initial states
        (chainsym.sweeps.grid). Default: one run per combination, no seed.
    client : dask.distributed.Client, optional
        Where to run; default a LocalCluster of ``workers`` processes. A script that
        starts one must guard its top level with ``if __name__ == "__main__":``.
    law : {"kinematic", "adaptive", "robust"}, optional
        Default the spec's controller.law.
    out : str or os.PathLike, optional
        A folder for runs.csv (written as runs end), sweep.json, heatmap.png, errors.png and
        runs.parquet (where pyarrow is installed).
    backend : {"compiled", "vm"}, default "compiled"
    resume : bool, default False
        Keep the rows already in ``out`` and run only the others (failed ones again).
    workers : int, optional
        Processes of the LocalCluster (default: the usable cores).
    progress : bool, default False
        Show a progress bar on stderr.
    settings : dict, optional
        Recorded in sweep.json (the command line passes its options).
    scheduler : str, optional
        A Dask scheduler's address (``tcp://host:8786``) to connect to after the grid is
        validated, within CHAINSYM_SCHEDULER_TIMEOUT seconds (instead of ``client``).
    allow_unused : bool, default False
        Sweep a path the law does not read (``controller.K`` under the kinematic law:
        every row the same); refused with a SpecError otherwise.

    Returns
    -------
    list of dict
        One row per run in grid order: the swept values as numbers (or lists, strings as
        given in YAML), ``seed``, ``status`` ('ok', 'incomplete' or 'failed'), ``reason``
        and the figures (``max_final_z_error``, ...). ``chainsym.as_columns`` turns it into
        columns, ``pandas.DataFrame(rows)`` into a table.

    Raises
    ------
    SpecError
        For a bad path, value, seed or combination (named; nothing runs), or a script
        without a main guard starting a LocalCluster.
    OutputError
        When ``out`` holds files chainsym did not write, or another sweep holds its lock.

    Examples
    --------
    >>> import chainsym
    >>> spec = chainsym.load_spec("paper-unicycle").with_values({"simulation.t_final": 1})
    >>> rows = chainsym.sweep(spec, {"controller.eps": [0.3, 0.5]}, law="kinematic",
    ...                       workers=2)                             # doctest: +SKIP
    >>> [r["controller.eps"] for r in rows]                          # doctest: +SKIP
    [0.3, 0.5]

    Notes
    -----
    The function is long for this reference only: its body checks the call, validates the
    grid and runs it with its stored rows (_checked_call, _validated_runs, _run_stored).
    """
    from .grid import parse_seeds
    law, backend = _checked_call(spec, values, law, backend, allow_unused)
    if client is None and scheduler is None:
        _require_main_guard()
    seed_list = parse_seeds(seeds)
    runs = _validated_runs(spec, values, seed_list, progress)
    if scheduler is not None and client is not None:
        raise SpecError("scheduler", "give a client or a scheduler address, not both",
                        "drop one of them")
    return _run_stored(spec, values, runs, seed_list, out, resume, client, scheduler, law,
                       backend, workers, progress, settings)


def refuse_unused(paths, law: str, form: str, allow: bool = False, where: str = "values",
                  fix: str = "pass law= the law that uses it, or allow_unused=True"
                  ) -> str | None:
    """A SpecError (at ``where``, ``fix`` the other way out) for swept ``paths`` the law
    does not read (model/usage.py); with ``allow`` their message instead (None: all read)."""
    from ..model.usage import unused_by, unused_message
    items = unused_by([str(p) for p in paths], law, form)
    if not items:
        return None
    text = unused_message(items, law)
    if allow:
        return text
    raise SpecError(where, f"{text}: every row would be the same",
                    f"sweep a field the {law} law uses, {fix}")


def _checked_call(spec, values, law: str | None, backend: str,
                  allow_unused: bool) -> tuple[str, str]:
    """(law, backend) of a sweep, once its spec, values, law and backend are checked and
    no swept path is unused by the law (unless ``allow_unused``)."""
    from ..model.vocabulary import require_law
    from ..artifacts.backends import backend as backend_of
    if not hasattr(spec, "with_values"):
        raise SpecError("spec", f"expected a Spec, got {type(spec).__name__}",
                        "pass chainsym.load_spec(...)")
    if not isinstance(values, Mapping):
        raise SpecError("values", "expected {dotted path: [values]}",
                        "pass e.g. {'controller.eps': [0.3, 0.5]}")
    law = require_law(spec.form, spec.controller.law if law is None else law, "law",
                      getattr(spec.model, "dynamics_given", True))
    backend = backend_of(backend).name
    if not allow_unused:
        refuse_unused(values, law, spec.form)
    return law, backend


def _validated_runs(spec, values, seed_list, progress: bool) -> list:
    """Every combination of ``values`` and seed, validated as a Spec (a large grid says
    how long that takes first, with ``progress``)."""
    import warnings
    from .grid import combinations, grid_size
    if progress and all(isinstance(v, (list, tuple)) for v in values.values()):
        total = grid_size(values, seed_list)
        if total >= ESTIMATE_FROM:
            print(f"validating {total:,} runs (about {total * VALIDATE_S:.0f} s)",
                  file=sys.stderr)
    with warnings.catch_warnings():           # the unused paths are named above
        warnings.simplefilter("ignore")
        return combinations(spec, values, seed_list)


def _run_stored(spec, values, runs, seed_list, out, resume, client, scheduler, law, backend,
                workers, progress, settings) -> list[dict]:
    """Run the grid with its rows stored in ``out`` (when given), on ``client`` or the
    scheduler at ``scheduler`` (connected only now: a bad grid never connects)."""
    from .grid import yaml_text
    from .store import RunsFile, identity
    paths = list(values)
    ident = identity(spec.hash, law, paths, [[yaml_text(v) for v in values[p]] for p in paths],
                     seed_list)
    store = RunsFile(Path(out), paths, resume, ident) if out is not None else None
    connected = None
    try:
        if scheduler is not None:
            from .connect import connect
            client = connected = connect(scheduler)
        return _run_grid(spec, values, runs, paths, seed_list, store, client, law, backend,
                         workers, progress, settings)
    except BaseException:
        if store:
            store.discard_if_unused()      # a sweep that failed before its first row
        raise
    finally:
        if connected is not None:
            connected.close()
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
    table, shown = [], []
    kept = {r["run_id"]: r for r in store.rows} if store else {}
    for r in runs:
        row = rows.get(r.run_id) or kept.get(r.run_id)
        if row is not None:
            shown.append({c: row.get(c) for c in columns(paths)})   # values as YAML text
            table.append({**shown[-1], **dict(r.values)})             # values as given
    if store:
        write_parquet(store.folder, store.rows, store.cols)
        from .plots import write_plots
        try:
            write_plots(store.folder, shown, paths, seed_list)
        except OSError as exc:
            raise OutputError(f"cannot write the sweep's plots into {store.folder}: "
                              f"{exc.strerror or exc}", "free some space; every row is in "
                              "runs.csv already") from exc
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
