#!/usr/bin/env python
"""chainsym performance benchmark: one run measures, side by side,

  (a)  chainsym compiled: CompiledEngine.run, many RK4 steps per call (strict build; also the
       -ffast-math build as (a-fast), and threads=2 as (a-2thr))
  (b)  chainsym vm: VMEngine (CasADi interpreter, one call per RK4 step of the whole team)
  (c)  NumPy: vectorised RK4 of the same closed loop (benchmarks/npkin.py)
  (d)  SciPy solve_ivp (RK45, DOP853) with the NumPy right-hand side (time-to-solution)
  (e)  hand-written C (benchmarks/handc/kinematic.c) through ctypes: scalar (strict),
       simd (-ffast-math + libmvec), omp (simd + 2 threads); and of the dynamic laws
       (benchmarks/handc/dynamic.c: adaptive, robust), scalar and simd, against which the
       part `dynamic` times chainsym's adaptive and robust laws

and `scale`: set-up time and peak RSS of whole `chainsym simulate` runs up to 10^5 agents
(10^6 with --big).

and prints ONE table of figures with their ratios against (e)-scalar measured in the same
run; writes benchmarks/results.json. `--quick` is a ~1-minute smoke run (and a self-check:
the correctness gate runs first and fails loudly). This file is the command line; the parts
live in the modules of the benchmarks package (see benchmarks/README.md).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
if __package__ in (None, ""):          # run as a script: benchmarks/ is a package of the checkout
    sys.path.insert(0, str(HERE.parent))

from benchmarks.timing import cpu_snapshot, elapsed, load_snapshot, log, others_cores  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="~1-minute smoke run")
    ap.add_argument("--graph", choices=("ring", "random"), default="ring",
                    help="graph for the per-agent-step figures (random: degree 4)")
    ap.add_argument("--root", default=None, help="artifact cache root (default: generated/)")
    ap.add_argument("--out", default=None,
                    help="results file (default benchmarks/results.json; --quick: "
                         "benchmarks/results-quick.json; --big with --only: "
                         "benchmarks/results-big.json)")
    ap.add_argument("--only", default=None,
                    help="comma list of parts: correctness,per_step,dynamic,car,network,diagnose,tts,"
                         "codegen,hit,memory,scale,big,sweep (correctness always runs)")
    ap.add_argument("--big", action="store_true",
                    help="part scale also at 1,000,000 agents (minutes; `make bench-big`)")
    ap.add_argument("--child", choices=("cold", "mem"), help=argparse.SUPPRESS)
    ap.add_argument("--m", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--impl", help=argparse.SUPPRESS)
    ap.add_argument("--delta", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        # a fresh process measuring one thing: import only benchmarks.build (and what it uses)
        from benchmarks.build import child_cold, child_mem
        if args.child == "cold":
            print(json.dumps(child_cold(args.m, args.root)))
            return 0
        if args.root:
            os.environ["CHAINSYM_GENERATED"] = args.root
        print(json.dumps(child_mem(args.impl, args.m, [float(v) for v in args.delta.split(",")])))
        return 0

    import numpy as np

    from benchmarks.build import part_codegen, part_memory
    from benchmarks.car import part_car
    from benchmarks.hit import part_hit
    from benchmarks.context import Ctx, machine_info
    from benchmarks.diagnose import part_diagnose
    from benchmarks.dynamic import part_dynamic
    from benchmarks.network import part_network
    from benchmarks.scale import part_scale
    from benchmarks.parts import part_big, part_correctness, part_per_step
    from benchmarks.report import build_table, print_table, write_results
    from benchmarks.sweep import part_sweep
    from benchmarks.tts import part_tts

    res: dict = {"mode": "quick" if args.quick else "full", "machine": machine_info(),
                 "parts_s": {}}
    log(f"chainsym benchmark ({res['mode']}) on {res['machine']['nproc']} x "
        f"{res['machine']['cpu_model']}, {res['machine']['compiler']}")
    t0 = time.perf_counter()
    ctx = Ctx(args)
    res["setup"] = {"artifact": str(ctx.art.path), "artifact_fast": str(ctx.art_fast.path),
                    "artifact_vm": str(ctx.art_vm.path),
                    "generate_s": {k: {"s": v[0], "hit": v[1]} for k, v in ctx.gen_times.items()},
                    "delta": [float(x) for x in ctx.delta],
                    "handc_flags": ctx.lib_cmds, "handc_simd_uses_libmvec": ctx.libmvec,
                    "chainsym_flags": list(ctx.art.manifest.flags),
                    "chainsym_fast_flags": list(ctx.art_fast.manifest.flags)}
    res["parts_s"]["setup"] = time.perf_counter() - t0
    log(f"setup: artifacts {ctx.art.path.name} (strict), {ctx.art_fast.path.name} (fast), "
        f"{ctx.art_vm.path.name} (vm); delta = {np.round(ctx.delta, 6).tolist()}")
    parts = [("correctness", part_correctness), ("per_step", part_per_step),
             ("dynamic", part_dynamic), ("car", part_car), ("network", part_network), ("diagnose", part_diagnose),
             ("tts", part_tts),
             ("codegen", part_codegen), ("hit", part_hit), ("memory", part_memory), ("scale", part_scale),
             ("big", part_big), ("sweep", part_sweep)]
    names = {name for name, _ in parts}
    only = set(args.only.split(",")) if args.only else None
    if only and only - names:
        ap.error(f"--only: unknown part(s) {', '.join(sorted(only - names))}; "
                 f"parts: {', '.join(n for n, _ in parts)}")
    for name, fn in parts:
        if only and name not in only and name != "correctness":
            continue
        t0 = time.perf_counter()
        snap = load_snapshot()
        res.setdefault("load", {})[name] = snap
        log(f"--- {name} (load average {snap['loadavg1']:.2f}, "
            f"{snap.get('procs_running', '?')} runnable)")
        c0 = cpu_snapshot()
        fn(ctx, res)
        res["parts_s"][name] = time.perf_counter() - t0
        oc = others_cores(c0, cpu_snapshot())
        snap["others_cores"] = oc
        log(f"--- {name} took {res['parts_s'][name]:.1f}s"
            + ("" if oc is None else f" (other processes kept {oc:.2f} cores busy)"))
    res["machine"]["loadavg_end"] = os.getloadavg()
    res["total_s"] = elapsed()
    rows = build_table(res)
    res["table"] = rows
    print()
    print_table(rows)
    print()
    print("time per part: " + ", ".join(f"{k} {v:.1f}s" for k, v in res["parts_s"].items())
          + f"; total {res['total_s']:.1f}s (load average {res['machine']['loadavg_start'][0]:.2f}"
          f" -> {res['machine']['loadavg_end'][0]:.2f})")
    # a partial run with --big (make bench-big) keeps the full run's results.json
    out = Path(args.out) if args.out else HERE / (
        "results-quick.json" if args.quick else
        "results-big.json" if args.big and args.only else "results.json")
    write_results(res, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
