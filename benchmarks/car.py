"""Part car: the kinematic law of the car-like robot (specs/car-like.yaml, n = 4, its
transverse function of two parameters and its chained map) through chainsym, against the
hand-written C of the same closed loop (handc/car.c), strict against scalar and -ffast-math
against simd, per m, in interleaved rounds as the paper robot's rows.

Every comparator is first checked against chainsym strict: the correctness gate (part 1,
through ``check_car``) at m = 300 over 100 steps on the ring and the random graph, and again
here at every m on the states the timed runs end in. A ratio whose check failed is not
reported (the table says CHECK FAILED)."""

from __future__ import annotations

import sys
import time

import numpy as np

from . import cases
from .context import Ctx
from .timing import log, measure_round_robin, summarise

TOL_STRICT = 1e-12       # hand scalar vs chainsym strict
TOL_FAST = 1e-9          # -ffast-math builds vs chainsym strict
DT = 1e-3
TAG = "car"


def impls_for(ctx: Ctx, m: int, graph=None) -> dict:
    """chainsym strict and -ffast-math, hand C scalar and simd, at m agents."""
    spec = ctx.car_spec(m, graph=graph)
    case = cases.car_case_from_spec(spec, ctx.car_delta)
    return {f"e-{TAG}-scalar": ctx.car_hand(case, "car-scalar"),
            f"e-{TAG}-simd": ctx.car_hand(case, "car-simd"),
            f"a-{TAG}": ctx.car_engine(spec),
            f"a-{TAG}-fast": ctx.car_engine(spec, fast=True)}


def compare(impls: dict, plan: dict | None = None) -> dict:
    """Relative max error of every comparator's state (X, Y, theta, phi, beta) against
    chainsym strict after the same steps from the same initial state."""
    if plan is not None:
        n = plan[f"a-{TAG}"][0]
        for k, im in impls.items():
            if plan[k][0] != n:
                im.reset()
                im.run(n)
    ref = impls[f"a-{TAG}"].state()
    out = {}
    for k, tol in ((f"e-{TAG}-scalar", TOL_STRICT), (f"e-{TAG}-simd", TOL_FAST),
                   (f"a-{TAG}-fast", TOL_FAST)):
        err = cases.rel_err(impls[k].state(), ref)
        out[k] = {"rel_err": err, "tol": tol, "ok": bool(err <= tol)}
    return out


def check_car(ctx: Ctx, m: int = 300, steps: int = 100) -> tuple[dict, list[str]]:
    """The gate of part 1: ring and random graph, the initial states equal, then `steps`
    steps, against chainsym strict."""
    out, failures = {}, []
    for graph in ("ring", "random"):
        impls = impls_for(ctx, m, graph=graph)
        a = impls[f"a-{TAG}"]
        s0 = a.state()
        row = {"initial_rel_err": max(cases.rel_err(impls[k].state(), s0)
                                      for k in impls if k.startswith("e-"))}
        if row["initial_rel_err"] != 0.0:
            failures.append(f"{graph} car: the hand C's initial state differs by "
                            f"{row['initial_rel_err']:.3g}")
        for im in impls.values():
            im.run(steps)
        row["moved_rel"] = cases.rel_err(s0, a.state())
        if row["moved_rel"] < 1e-3:
            failures.append(f"{graph} car: the state barely moved (vacuous check)")
        for k, c in compare(impls).items():
            row[k] = c["rel_err"]
            if not c["ok"]:
                failures.append(f"{graph} car: ({k}) differs from (a-{TAG}) by "
                                f"{c['rel_err']:.3g} relative after {steps} steps "
                                f"(tolerance {c['tol']:g})")
        out[f"{graph}/{TAG}"] = row
        log(f"correctness {graph} car-like kinematic m={m}, {steps} steps: moved "
            f"{row['moved_rel']:.3g}; "
            + ", ".join(f"{k} {v:.1e}" for k, v in row.items() if k != "moved_rel"))
    return out, failures


def part_car(ctx: Ctx, res: dict) -> None:
    a = ctx.args
    ms = [100, 1000] if a.quick else [100, 1000, 10000]
    target = 0.03 if a.quick else 0.12
    out = {}
    for m in ms:
        t_m = time.perf_counter()
        repeats = 3 if a.quick else 5
        impls = impls_for(ctx, m)
        plan, samples = measure_round_robin(impls, m, repeats, target, ref=f"a-{TAG}")
        chk = compare(impls, plan)
        row = summarise(samples, plan, base=f"e-{TAG}-scalar", second=f"e-{TAG}-simd")
        for k, c in chk.items():
            row[k]["check"] = c
        blk = {TAG: {"impls": row, "repeats": repeats, "check_steps": plan[f"a-{TAG}"][0],
                     "check_ok": all(c["ok"] for c in chk.values())}}
        log(f"m={m:>6} car: " + ", ".join(
            f"{k} {row[k]['ns_per_agent_step']['median']:.0f}" for k in row)
            + " ns/agent-step; check after "
            f"{plan[f'a-{TAG}'][0]} steps: " + ", ".join(
                f"{k} {c['rel_err']:.1e}{'' if c['ok'] else ' FAILED'}" for k, c in chk.items()))
        if not blk[TAG]["check_ok"]:
            print(f"CHECK FAILURE m={m} car: ratios not reported", file=sys.stderr)
        blk["wall_s"] = time.perf_counter() - t_m
        out[str(m)] = blk
    res["car"] = {"target_s_per_sample": target, "dt": DT, "graph": a.graph,
                  "box": cases.CAR_BOX, "delta": [float(x) for x in np.asarray(ctx.car_delta)],
                  "tolerance_strict": TOL_STRICT, "tolerance_fast_math": TOL_FAST,
                  "by_m": out}
