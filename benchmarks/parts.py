"""Parts 1, 2 and 7 of the benchmark: the correctness gate (every implementation against
chainsym compiled), ns per agent-step over m (interleaved rounds), and 100,000 agents x 1,000
steps through chainsym's simulate()."""

from __future__ import annotations

import sys
import time

import numpy as np

from . import car, cases, dynamic
from .context import Ctx
from .timing import BUDGET_S, elapsed, log, measure_round_robin, summarise


def part_correctness(ctx: Ctx, res: dict) -> None:
    """(b), (c), (e) against (a) after 100 steps: strict builds to 1e-9 relative."""
    steps, m = 100, 300        # m > 256: the driver's OpenMP path is taken with threads=2
    out = {}
    failures = []
    for graph in ("ring", "random"):
        spec = ctx.spec(m, graph=graph)
        case = cases.case_from_spec(spec, ctx.delta)
        if graph == "ring":
            alt = cases.ring_case(m, ctx.delta)
            for f in ("rowptr", "col", "w", "b", "eps", "S0", "sd0"):
                if not np.array_equal(getattr(alt, f), getattr(case, f)):
                    failures.append(f"ring_case.{f} differs from chainsym's spec/graph")
        impls = {
            "a": ctx.engine(spec),
            "a-fast": ctx.engine(spec, fast=True),
            "b": ctx.engine(spec, backend="vm"),
            "c": ctx.numpy(case),
            "e-scalar": ctx.hand(case, "scalar"),
            "e-simd": ctx.hand(case, "simd"),
        }
        if graph == "ring":     # threaded runs once (slow when another process holds a core)
            impls["a-2thr"] = ctx.engine(spec, threads=2)
            impls["e-omp2"] = ctx.hand(case, "omp", threads=2)
        states = {}
        for k, im in impls.items():
            im.run(steps)
            states[k] = im.state()
        ref = states["a"]
        moved = cases.rel_err(case.S0, ref)
        tol = {"b": 1e-9, "c": 1e-9, "e-scalar": 1e-9, "a-2thr": 1e-9,
               "a-fast": 1e-6, "e-simd": 1e-6, "e-omp2": 1e-6}
        row = {"moved_rel": moved}
        for k in tol:
            if k not in states:
                continue
            err = cases.rel_err(states[k], ref)
            row[k] = err
            if not err <= tol[k]:
                failures.append(f"{graph}: ({k}) differs from (a) by {err:.3g} relative after "
                                f"{steps} steps (tolerance {tol[k]:g})")
        out[graph] = row
        log(f"correctness {graph} m={m}, {steps} steps: state moved {moved:.3g} (rel); "
            + ", ".join(f"{k} {v:.1e}" for k, v in row.items() if k != "moved_rel"))
    if moved < 1e-3:
        failures.append("the state barely moved; the comparison would be vacuous")
    # the dynamic laws' hand C (handc/dynamic.c) against chainsym, whole state
    dyn, dyn_fail = dynamic.check_dynamic(ctx, m, steps)
    failures += dyn_fail
    # the car-like robot's hand C (handc/car.c) when part car runs
    car_out = None
    if ctx.wants("car"):
        car_out, car_fail = car.check_car(ctx, m, steps)
        failures += car_fail
    res["correctness"] = {"steps": steps, "m": m, "relative_max_error_vs_a": out,
                          "tolerance_strict": 1e-9, "tolerance_fast_math": 1e-6,
                          "dynamic": {"relative_max_error_vs_a": dyn,
                                      "tolerance_strict": dynamic.TOL_STRICT,
                                      "tolerance_fast_math": dynamic.TOL_FAST,
                                      "robust_boundary_layer": dynamic.ROBUST_PHI}}
    if car_out is not None:
        res["correctness"]["car"] = {"relative_max_error_vs_a": car_out,
                                     "tolerance_strict": car.TOL_STRICT,
                                     "tolerance_fast_math": car.TOL_FAST}
    if failures:
        for f in failures:
            print("CORRECTNESS FAILURE:", f, file=sys.stderr)
        raise SystemExit(2)



def part_per_step(ctx: Ctx, res: dict) -> None:
    a = ctx.args
    ms = [10, 1000] if a.quick else [10, 100, 1000, 10000, 100000]
    repeats = 3 if a.quick else 5
    target = 0.03 if a.quick else 0.12
    out = {}
    for m in ms:
        t_m = time.perf_counter()
        t0 = time.perf_counter()
        spec = ctx.spec(m)
        spec_s = time.perf_counter() - t0
        case = cases.case_from_spec(spec, ctx.delta)
        impls = {"e-scalar": ctx.hand(case, "scalar"), "e-simd": ctx.hand(case, "simd"),
                 "a": ctx.engine(spec), "a-fast": ctx.engine(spec, fast=True)}
        if m <= 10000:
            impls["c"] = ctx.numpy(case)
            if m <= (1000 if a.quick else 10000):
                impls["b"] = ctx.engine(spec, backend="vm")
        if m >= 10000:
            impls["a-2thr"] = ctx.engine(spec, threads=2)
            impls["e-omp2"] = ctx.hand(case, "omp", threads=2)
        # the dynamic laws' compiled rows are part dynamic's (against their own hand C);
        # their vm rows stay here
        for law in ("adaptive", "robust"):
            if m <= 100:
                impls[f"b-{law}"] = ctx.engine(ctx.spec(m, law=law), law=law, backend="vm")
        plan, samples = measure_round_robin(impls, m, repeats, target)
        row = summarise(samples, plan)
        out[str(m)] = {"spec_build_s": spec_s, "impls": row,
                       "wall_s": time.perf_counter() - t_m}
        log(f"m={m:>6}: " + ", ".join(f"{k} {row[k]['ns_per_agent_step']['median']:.0f}"
                                      for k in row) + " ns/agent-step")
    res["per_agent_step"] = {"repeats": repeats, "target_s_per_sample": target,
                             "dt": 1e-3, "graph": a.graph, "by_m": out}



def part_big(ctx: Ctx, res: dict) -> None:
    from chainsym.pipeline import simulate
    a = ctx.args
    m = 100000
    steps = 20 if a.quick else 1000
    est = res.get("per_agent_step", {}).get("by_m", {}).get(str(m), {}).get("impls", {})
    med = {k: est[k]["ns_per_agent_step"]["median"] for k in ("a", "a-2thr") if k in est}
    # both cores where it pays: 2 threads when this run measured them faster at this m
    threads = 2 if ("a-2thr" not in med or med["a-2thr"] < med.get("a", 1e300)) else 1
    per = med.get("a-2thr" if threads == 2 else "a", 400.0)
    need = per * 1e-9 * m * steps + 15
    if elapsed() + need > BUDGET_S:
        steps_run = max(10, int((BUDGET_S - elapsed() - 10) / (per * 1e-9 * m)))
        log(f"100k: time budget allows {steps_run} steps, not {steps}")
        steps = min(steps, steps_run)
    spec = ctx.spec(m, t_final=steps * 1e-3, record_every=max(1, steps // 4))
    if a.quick:
        # smoke only: the engine directly (simulate()'s O(m) Python set-up and summary
        # cost ~10 s at this m; the full run includes them)
        t0 = time.perf_counter()
        im = ctx.engine(spec, threads=threads)
        t1 = time.perf_counter()
        im.run(steps)
        loop = time.perf_counter() - t1
        wall = time.perf_counter() - t0
        st = im.state()
        res["big"] = {"m": m, "steps": steps, "threads": threads, "via": "CompiledEngine.run",
                      "wall_s": wall, "engine_wall_s": loop, "complete": True,
                      "finite": bool(np.all(np.isfinite(st))),
                      "ns_per_agent_step": loop / (m * steps) * 1e9}
    else:
        t0 = time.perf_counter()
        r = simulate(spec, "kinematic", artifact=ctx.art, threads=threads)
        wall = time.perf_counter() - t0
        res["big"] = {"m": m, "steps": steps, "threads": threads, "via": "simulate()",
                      "wall_s": wall,
                      "engine_wall_s": r.summary.wall_time_s, "complete": r.complete,
                      "finite": bool(np.all(np.isfinite(r.data["x"]))),
                      "ns_per_agent_step": r.summary.wall_time_s / (m * steps) * 1e9,
                      "max_final_x_error": r.summary.max_final_x_error}
    b = res["big"]
    log(f"100k x {steps} via {b['via']} (threads={threads}): {wall:.1f}s (loop {b['engine_wall_s']:.1f}s,"
        f" {b['ns_per_agent_step']:.0f} ns/agent-step), complete={b['complete']}, "
        f"finite={b['finite']}")

