"""``chainsym sweep``: the product of --set values and --seeds, run on Dask workers, into
results/<name>/sweep/ (runs.csv, runs.parquet where pyarrow is installed, sweep.json,
heatmap.png, errors.png, failures.txt).

Exit status: 0 when every run completed, 3 when some run failed or stopped (their rows say
why), 2 for a bad --set, --seeds or combination (nothing runs), 130 when interrupted (the
rows written so far are kept: rerun with --resume).
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from ..artifacts.backends import NAMES as BACKEND_NAMES
from ..errors import Interruption, SimulationError, SpecError
from .common import load

EXAMPLE = """examples:
  chainsym sweep paper-unicycle --set controller.eps=0.3,0.5 \\
      --set 'controller.K=[20,20],[50,50],[80,80]' --seeds 4 --law adaptive \\
      --set simulation.t_final=2
  writes 24 rows to results/paper-unicycle/sweep/runs.csv and heatmap.png (eps x K)

values are YAML, split on commas outside brackets; --seeds N is 0..N-1, A..B inclusive. A
seed sets team.initial.seed of a counted team; for listed agents it adds a uniform offset in
[-0.05, 0.05] (default_rng(seed)) to every component of each agent's q0 / x0."""


def add_parser(sub, parents=()) -> None:
    """Register ``sweep`` on the sub-command parsers ``sub`` (``parents``: the options every
    subcommand takes, such as --debug)."""
    from ..model.vocabulary import LAWS
    sw = sub.add_parser("sweep", help="run a grid of --set values x seeds on Dask workers",
                        epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter,
                        parents=list(parents))
    sw.add_argument("spec", help="the chainsym YAML spec the runs start from")
    sw.add_argument("--set", action="append", default=[], dest="sets", metavar="PATH=V1,V2",
                    help="a dotted path (docs/spec.md) and its values in YAML syntax; "
                         "repeat for a grid")
    sw.add_argument("--seeds", help="N (seeds 0..N-1) or A..B (inclusive)")
    sw.add_argument("--law", choices=LAWS, help="the law of every run (default: the spec's)")
    sw.add_argument("--scheduler", default="local",
                    help="local (a LocalCluster on this machine) or a scheduler address, "
                         "e.g. tcp://10.0.0.5:8786 (default: local)")
    sw.add_argument("--workers", type=int, help="local workers (default: the usable cores)")
    sw.add_argument("--backend", choices=BACKEND_NAMES, default="compiled",
                    help="compiled C or CasADi's interpreter (default: compiled)")
    sw.add_argument("--out", help="results folder (default results/<name>/sweep)")
    sw.add_argument("--resume", action="store_true",
                    help="keep the rows already in runs.csv and run only the others")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.add_argument("--allow-unused", action="store_true", dest="allow_unused",
                    help="run a --set path the law does not use (its rows are the same)")
    sw.set_defaults(func=cmd_sweep)


def cmd_sweep(args) -> int:
    from ..sweeps.execute import refuse_unused, sweep
    from ..sweeps.grid import parse_seeds, parse_set
    spec = load(args.spec)
    values: dict = {}
    for text in args.sets:
        path, vals = parse_set(text)
        if path in values:
            raise SpecError("--set", f"{path} is given twice", "give each path once, with "
                            "all its values")
        values[path] = vals
    seeds = parse_seeds(args.seeds)
    if args.workers is not None and args.workers < 1:
        raise SpecError("--workers", f"must be >= 1, got {args.workers}", "give e.g. 2")
    law = args.law or spec.controller.law
    unused = refuse_unused(values, law, spec.form, bool(args.allow_unused), "--set",
                           "pick the law that uses it with --law, or pass --allow-unused")
    if unused:
        print(f"warning: {unused}: its rows are the same", file=sys.stderr)
    out = Path(args.out) if args.out else Path("results") / spec.name / "sweep"
    previous = _raise_on_sigterm()
    try:                                   # sweep validates every combination, then connects
        table = sweep(spec, values, seeds=seeds, law=law, out=out,
                      scheduler=None if args.scheduler == "local" else args.scheduler,
                      backend=args.backend, resume=args.resume, workers=args.workers,
                      progress=not args.quiet, allow_unused=True,
                      settings={"spec": str(args.spec), "scheduler": args.scheduler,
                                "workers": args.workers})
    except (KeyboardInterrupt, _Terminated) as exc:
        name = "SIGTERM" if isinstance(exc, _Terminated) else "SIGINT"
        raise Interruption(name, f"sweep stopped by {name}; the finished runs are in "
                           f"{out / 'runs.csv'}", "rerun the same command with --resume") \
            from None
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    bad = [r for r in table if r["status"] != "complete"]
    print(f"{len(table)} runs, {len(table) - len(bad)} complete; results in {out}")
    if bad:
        raise SimulationError(f"{len(bad)} of {len(table)} runs did not complete (listed in "
                              f"{out / 'failures.txt'})", "see each row's reason in runs.csv")
    return 0


class _Terminated(BaseException):
    """SIGTERM during a sweep, raised in the main thread like SIGINT's KeyboardInterrupt."""


def _raise_on_sigterm():
    """Make SIGTERM raise _Terminated (so the workers are stopped and the rows kept are
    named); returns the previous handler, or None where it cannot be set."""
    def handler(signum, frame):
        raise _Terminated()
    try:
        return signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):          # not the main thread, or no signals here
        return None
