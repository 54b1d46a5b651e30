"""The dynamic laws against their same-work comparator: chainsym's compiled
adaptive and robust laws against the hand-written C of the same closed loop
(handc/dynamic.c), strict against scalar and -ffast-math against simd, per m.

Every comparator is first checked against chainsym: the correctness gate (part 1, through
``check_dynamic``) at m = 300 over 100 steps, and again here at every m on the states the
timed runs end in. A ratio whose check failed is not reported (the table says CHECK FAILED).

The robust law is run with a boundary layer (``controller.boundary_layer`` = ROBUST_PHI, in
chainsym and in the hand C alike): with sign(s), rounding alone moves the run by ~5e-2 within
a second (docs/math.md, section 12) and no comparison to rounding is possible; with a layer
wide enough for the step the law is continuous and the check holds to ~1e-14. sat(s/phi) is
branch-free (fmin/fmax), so the work per agent does not depend on phi."""

from __future__ import annotations

import sys
import time

from . import cases
from .context import Ctx
from .timing import log, measure_round_robin, summarise

ROBUST_PHI = 5.0e4
TOL_STRICT = 1e-12       # hand scalar vs chainsym strict (measured ~1e-14 over 5,000 steps)
TOL_FAST = 1e-9          # -ffast-math builds vs chainsym strict
RANDOM_BOX = [[-0.5, 0.5], [-0.5, 0.5], [-0.25, 0.25]]
LAWS = (("adaptive", "adaptive", None), ("robust-bl", "robust", ROBUST_PHI))


def impls_for(ctx: Ctx, m: int, tag: str, law: str, phi, graph=None, box=None):
    """chainsym strict and -ffast-math, hand C scalar and simd, of one law at m agents."""
    spec = ctx.spec(m, law=law, graph=graph, boundary_layer=phi, box=box)
    case = cases.dyn_case_from_spec(spec, ctx.delta, law)
    v = law[:3]
    impls = {f"e-{tag}-scalar": ctx.dyn_hand(case, f"{v}-scalar"),
             f"e-{tag}-simd": ctx.dyn_hand(case, f"{v}-simd"),
             f"a-{tag}": ctx.engine(spec, law=law),
             f"a-{tag}-fast": ctx.engine(spec, law=law, fast=True)}
    return impls


def compare(impls: dict, tag: str, plan: dict | None = None) -> dict:
    """Relative max error of every comparator's state against chainsym strict, with its
    tolerance and verdict. Every implementation is at the state its last timed call left
    (plan: steps per call, each call from the initial state); one whose last call took
    another number of steps than the reference's is run again for the comparison."""
    if plan is not None:
        n = plan[f"a-{tag}"][0]
        for k, im in impls.items():
            if plan[k][0] != n:
                im.reset()
                im.run(n)
    ref = impls[f"a-{tag}"].state()
    out = {}
    for k, tol in ((f"e-{tag}-scalar", TOL_STRICT), (f"e-{tag}-simd", TOL_FAST),
                   (f"a-{tag}-fast", TOL_FAST)):
        err = cases.rel_err(impls[k].state(), ref)
        out[k] = {"rel_err": err, "tol": tol, "ok": bool(err <= tol)}
    return out


def check_dynamic(ctx: Ctx, m: int = 300, steps: int = 100) -> tuple[dict, list[str]]:
    """The gate of part 1: both laws, ring and random graph, from the same state: the hand
    C's own matched initial velocities, then `steps` steps, against chainsym strict. On the
    degree-4 random graph the dynamic laws diverge within ~6 steps from the +-1 m box (both
    chainsym and the hand C, at the same step): it starts from +-0.5 m."""
    out, failures = {}, []
    for graph, box in (("ring", None), ("random", RANDOM_BOX)):
        for tag, law, phi in LAWS:
            impls = impls_for(ctx, m, tag, law, phi, graph=graph, box=box)
            out[f"{graph}/{tag}"] = gate_row(impls, tag, graph, steps, failures,
                                             "matched_u_rel_err", "matched initial state",
                                             TOL_STRICT, f"{tag} m={m}")
    return out, failures


def gate_row(impls: dict, tag: str, graph: str, steps: int, failures: list[str],
             start_key: str, start_word: str, start_tol: float, what: str) -> dict:
    """One case of a gate: the comparators start within ``start_tol`` of chainsym strict,
    move, and agree after ``steps`` steps (``compare``); failures are appended, the row of
    relative errors returned and logged."""
    a = impls[f"a-{tag}"]
    s0 = a.state()
    row = {start_key: max(cases.rel_err(impls[k].state(), s0)
                          for k in impls if k.startswith("e-"))}
    if not row[start_key] <= start_tol:
        failures.append(f"{graph} {tag}: the hand C's {start_word} differs "
                        f"by {row[start_key]:.3g}")
    for im in impls.values():
        im.run(steps)
    row["moved_rel"] = cases.rel_err(s0, a.state())
    if row["moved_rel"] < 1e-3:
        failures.append(f"{graph} {tag}: the state barely moved (vacuous check)")
    for k, c in compare(impls, tag).items():
        row[k] = c["rel_err"]
        if not c["ok"]:
            failures.append(f"{graph} {tag}: ({k}) differs from (a-{tag}) by "
                            f"{c['rel_err']:.3g} relative after {steps} steps "
                            f"(tolerance {c['tol']:g})")
    log(f"correctness {graph} {what}, {steps} steps: moved {row['moved_rel']:.3g}; "
        + ", ".join(f"{k} {v:.1e}" for k, v in row.items() if k != "moved_rel"))
    return row


def timed_block(impls: dict, tag: str, m: int, repeats: int, target: float) -> dict:
    """Interleaved rounds of ``impls`` at m agents, the check of their end states and the
    summary of their times (ratios against the hand C scalar and simd); logged."""
    plan, samples = measure_round_robin(impls, m, repeats, target, ref=f"a-{tag}")
    # every implementation ends its last sample N steps from the same initial state
    chk = compare(impls, tag, plan)
    row = summarise(samples, plan, base=f"e-{tag}-scalar", second=f"e-{tag}-simd")
    for k, c in chk.items():
        row[k]["check"] = c
    blk = {"impls": row, "repeats": repeats, "check_steps": plan[f"a-{tag}"][0],
           "check_ok": all(c["ok"] for c in chk.values())}
    log(f"m={m:>6} {tag}: " + ", ".join(
        f"{k} {row[k]['ns_per_agent_step']['median']:.0f}" for k in row)
        + " ns/agent-step; check after "
        f"{plan[f'a-{tag}'][0]} steps: " + ", ".join(
            f"{k} {c['rel_err']:.1e}{'' if c['ok'] else ' FAILED'}" for k, c in chk.items()))
    if not blk["check_ok"]:
        print(f"CHECK FAILURE m={m} {tag}: ratios not reported", file=sys.stderr)
    return blk


def part_dynamic(ctx: Ctx, res: dict) -> None:
    a = ctx.args
    ms = [100, 1000] if a.quick else [100, 1000, 10000, 100000]
    target = 0.03 if a.quick else 0.12
    out = {}
    for m in ms:
        t_m = time.perf_counter()
        # at 100,000 agents a sample is >= 20 steps (~1 s): 3 rounds, the adaptive law only
        repeats = 3 if a.quick or m > 10000 else 5
        blk = {}
        for tag, law, phi in LAWS:
            if law == "robust" and m > 10000:
                continue
            blk[tag] = timed_block(impls_for(ctx, m, tag, law, phi), tag, m, repeats, target)
        blk["wall_s"] = time.perf_counter() - t_m
        out[str(m)] = blk
    res["dynamic"] = {"target_s_per_sample": target, "dt": 1e-3,
                      "graph": a.graph, "robust_boundary_layer": ROBUST_PHI,
                      "tolerance_strict": TOL_STRICT, "tolerance_fast_math": TOL_FAST,
                      "by_m": out}
