"""Part car: the kinematic law of the car-like robot (specs/car-like.yaml, n = 4, its
transverse function of two parameters and its chained map) through chainsym, against the
hand-written C of the same closed loop (handc/car.c), strict against scalar and -ffast-math
against simd, per m, in interleaved rounds as the paper robot's rows.

Every comparator is first checked against chainsym strict: the correctness gate (part 1,
through ``check_car``) at m = 300 over 100 steps on the ring and the random graph, and again
here at every m on the states the timed runs end in. A ratio whose check failed is not
reported (the table says CHECK FAILED)."""

from __future__ import annotations

import time

import numpy as np

from . import cases
from .context import Ctx
from .dynamic import TOL_FAST, TOL_STRICT, gate_row, timed_block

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


def check_car(ctx: Ctx, m: int = 300, steps: int = 100) -> tuple[dict, list[str]]:
    """The gate of part 1: ring and random graph, the initial states equal, then `steps`
    steps, against chainsym strict."""
    out, failures = {}, []
    for graph in ("ring", "random"):
        out[f"{graph}/{TAG}"] = gate_row(impls_for(ctx, m, graph=graph), TAG, graph, steps,
                                         failures, "initial_rel_err", "initial state", 0.0,
                                         f"car-like kinematic m={m}")
    return out, failures


def part_car(ctx: Ctx, res: dict) -> None:
    a = ctx.args
    ms = [100, 1000] if a.quick else [100, 1000, 10000]
    target = 0.03 if a.quick else 0.12
    out = {}
    for m in ms:
        t_m = time.perf_counter()
        repeats = 3 if a.quick else 5
        blk = {TAG: timed_block(impls_for(ctx, m), TAG, m, repeats, target)}
        blk["wall_s"] = time.perf_counter() - t_m
        out[str(m)] = blk
    res["car"] = {"target_s_per_sample": target, "dt": DT, "graph": a.graph,
                  "box": cases.CAR_BOX, "delta": [float(x) for x in np.asarray(ctx.car_delta)],
                  "tolerance_strict": TOL_STRICT, "tolerance_fast_math": TOL_FAST,
                  "by_m": out}
