"""Part ``sweep``: a sweep of many short runs through chainsym.sweep on a LocalCluster
against the same runs done in one process in a loop (the artifact prebuilt for both).

Figures: seconds per run in the loop; the sweep's overhead per run with one worker
((sweep_1 - loop) / runs); the speed-up of two workers over the loop (target >= 1.7x for
runs of >= 0.1 s on a 2-core machine). Cluster start-up is measured separately.
"""

from __future__ import annotations

import time

from .context import Ctx
from .timing import log

RUNS = 40
T_FINAL = 40.0         # about 0.14 s of kinematic law per run on the paper robot


def part_sweep(ctx: Ctx, res: dict) -> None:
    import os

    import chainsym
    from chainsym.sweeps.grid import combinations
    from dask.distributed import Client, LocalCluster
    os.environ["CHAINSYM_GENERATED"] = str(ctx.root)
    runs = RUNS // 2 if ctx.args.quick else RUNS
    base = chainsym.load_spec(str(ctx_path())).with_values({"simulation.t_final": T_FINAL})
    values = {"controller.eps": [0.3, 0.4]}
    seeds = runs // 2
    specs = [r.spec for r in combinations(base, values, list(range(seeds)))]
    art = chainsym.build(specs[0])
    loops = []

    def in_loop():
        t0 = time.perf_counter()
        got = [chainsym.simulate(s, law="kinematic", artifact=art).summary for s in specs]
        loops.append(time.perf_counter() - t0)
        return got

    loop = in_loop()
    out = {"runs": len(specs), "t_final": T_FINAL}
    for n in (1, 2):
        t0 = time.perf_counter()
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=50)
        client = Client(cluster)
        client.run(lambda: None)
        start_s = time.perf_counter() - t0
        chainsym.sweep(base, values, seeds=seeds, client=client, law="kinematic")  # warm
        t0 = time.perf_counter()
        table = chainsym.sweep(base, values, seeds=seeds, client=client, law="kinematic")
        wall = time.perf_counter() - t0
        client.close()
        cluster.close()
        same = [r["max_final_z_error"] for r in table] == [s.max_final_z_error for s in loop]
        out[f"workers_{n}"] = {"wall_s": wall, "startup_s": start_s, "same_as_loop": same}
        in_loop()          # the loop again after each sweep: the host's speed drifts
        log(f"sweep {len(specs)} runs: loops {', '.join(f'{x:.2f}' for x in loops)} s, "
            f"{n} worker(s) {wall:.2f} s (start-up {start_s:.1f} s), rows equal: {same}")
    loop_s = sorted(loops)[len(loops) // 2]          # the median of the three loops
    out.update(loop_s=loop_s, loops_s=loops, per_run_s=loop_s / len(specs))
    out["overhead_per_run_s"] = (out["workers_1"]["wall_s"] - loop_s) / len(specs)
    out["speedup_2"] = loop_s / out["workers_2"]["wall_s"]
    log(f"sweep overhead per run {out['overhead_per_run_s'] * 1e3:.1f} ms, speed-up with 2 "
        f"workers {out['speedup_2']:.2f}x")
    res["sweep"] = out


def ctx_path():
    from pathlib import Path
    return Path(__file__).resolve().parent.parent / "specs" / "paper-unicycle.yaml"
