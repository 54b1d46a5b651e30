"""The network exchange's cost: chainsym's compiled kinematic law on the ring,
per agent-step, with the ideal exchange (no network block) as the baseline of the same
rounds, against the network exchange with nothing lost (loss: 0: the network code path),
a delay of DELAY_STEPS steps with loss, and the same with noise (docs/math.md, section 13).

Gate: the run through the network exchange with loss 0 must equal the ideal run bitwise
(the same arithmetic, in the same order); otherwise no figure is reported.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .context import Ctx
from .timing import log, measure_round_robin, ratios, stats

DELAY_STEPS = 10
LOSS = 0.1
NOISE = 1.0e-4


def _networks(dt: float) -> dict:
    from chainsym.model.spec import Network
    return {"n-ideal": None,
            "n-zero": Network(loss=0.0),
            "n-delay-loss": Network(delay=DELAY_STEPS * dt, loss=LOSS, seed=1),
            "n-delay-loss-noise": Network(delay=DELAY_STEPS * dt, loss=LOSS, noise=NOISE,
                                          seed=1)}


def part_network(ctx: Ctx, res: dict) -> None:
    from chainsym.model.limits import ring_buffer_bytes
    a = ctx.args
    ms = [1000] if a.quick else [1000, 10000, 100000]
    target = 0.03 if a.quick else 0.12
    out = {}
    for m in ms:
        t_m = time.perf_counter()
        spec = ctx.spec(m)
        dt = spec.simulation.dt
        impls = {k: ctx.engine(dataclasses.replace(spec, network=net) if net else spec)
                 for k, net in _networks(dt).items()}
        repeats = 3 if a.quick or m > 10000 else 5
        plan, samples = measure_round_robin(impls, m, repeats, target, ref="n-ideal")
        n = plan["n-ideal"][0]
        for k in ("n-ideal", "n-zero"):
            if plan[k][0] != n:
                impls[k].reset()
                impls[k].run(n)
        gate = bool(np.array_equal(impls["n-ideal"].state(), impls["n-zero"].state()))
        row = {k: {"steps_per_call": plan[k][0], "calls_per_sample": plan[k][1],
                   "ns_per_agent_step": stats(xs), "samples": xs,
                   "ratio_vs_ideal": ratios(xs, samples["n-ideal"])}
               for k, xs in samples.items()}
        out[str(m)] = {"impls": row, "gate_zero_loss_bitwise": gate, "repeats": repeats,
                       "ring_bytes": ring_buffer_bytes(DELAY_STEPS, spec.n, m, False)}
        log(f"m={m:>6} network: " + ", ".join(
            f"{k} {row[k]['ns_per_agent_step']['median']:.0f}" for k in row)
            + f" ns/agent-step; loss 0 == ideal bitwise: {gate} "
            f"({time.perf_counter() - t_m:.1f}s)")
    res["network"] = {"by_m": out, "delay_steps": DELAY_STEPS, "loss": LOSS, "noise": NOISE,
                      "law": "kinematic", "graph": a.graph}


LABELS = {"n-ideal": "(n) ideal exchange (no network block; baseline of its rows)",
          "n-zero": "(n) network exchange, loss 0",
          "n-delay-loss": f"(n) delay {DELAY_STEPS} steps + loss {LOSS:g}",
          "n-delay-loss-noise": f"(n) delay {DELAY_STEPS} steps + loss {LOSS:g} + noise "
                                f"{NOISE:g}"}


def network_rows(res: dict, add) -> None:
    """Part network: ns/agent-step of each exchange and its ratio to the ideal one."""
    nw = res.get("network", {}).get("by_m", {})
    for k, label in LABELS.items():
        for m, blk in nw.items():
            d = blk["impls"].get(k)
            if d is None:
                continue
            ok = blk["gate_zero_loss_bitwise"]
            note = f"{d['steps_per_call']} steps/call x {d['calls_per_sample']}"
            if k == "n-delay-loss":
                note += f"; delay history {blk['ring_bytes'] / 2 ** 20:.2f} MiB"
            if not ok:
                note += "; GATE FAILED (loss 0 differs from the ideal run)"
            add(label, int(m), d["ns_per_agent_step"], "ns/agent-step",
                d["ratio_vs_ideal"] if ok else None, "", None, note)
