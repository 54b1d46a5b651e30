"""Part 3 of the benchmark: what the compiled hot loop is made of.

* libm calls per agent and stage in the generated kernels of the kinematic law (counted in
  the kernel C source: pre, the stage's final kernel, out) against the hand-written C (two
  sines and two cosines per agent and stage: theta and beta);
* the kernel split: the time-only terms hoisted to once per stage (h), and the cache k1
  that pre hands to the final kernel;
* whether the -ffast-math build calls glibc's vector libm (_ZGV* symbols), i.e. whether the
  agent loops were vectorised across agents;
* the per-stage cost that does not depend on m: a leader-only run (m = 0), ns per step.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np

from . import cases
from .context import Ctx
from .timing import log, stats

_CALL = re.compile(r"\b(sin|cos|tan|exp|log|sqrt|pow|atan2|tanh|sincos)\(")


def kernel_calls(source: Path) -> dict[str, dict[str, int]]:
    """{kernel function: {libm function: calls in its body}} from a kernel_<law>.c file."""
    text = source.read_text()
    out: dict[str, dict[str, int]] = {}
    for m in re.finditer(r"^static \w+ (cs_\w+)\(.*?\n}\n", text, re.S | re.M):
        calls: dict[str, int] = {}
        for fn in _CALL.findall(m.group(0).split("{", 1)[1]):
            calls[fn] = calls.get(fn, 0) + 1
        out[m.group(1)] = calls
    return out


def vector_libm(lib: Path) -> list[str]:
    """The vector libm entry points (_ZGV...) a shared library calls."""
    nm = shutil.which("nm")
    if nm is None:
        return []
    text = subprocess.run([nm, "-D", str(lib)], capture_output=True, text=True).stdout
    return sorted({ln.split()[-1] for ln in text.splitlines() if "_ZGV" in ln})


def part_diagnose(ctx: Ctx, res: dict) -> None:
    """What the generated hot loop is made of (see the module docstring)."""
    man, fman = ctx.art.manifest, ctx.art_fast.manifest
    kern = man.kernel("kinematic")
    calls = kernel_calls(ctx.art.path / kern.source)
    log("libm calls per agent in the kinematic kernels: " + "; ".join(
        f"{k}: {v}" for k, v in calls.items() if k != "cs_glob")
        + f"; once per stage (cs_glob: leader + {kern.nh} hoisted terms): "
        + str(calls.get("cs_glob")))
    vec = vector_libm(ctx.art_fast.library)
    log(f"-ffast-math build calls {len(vec)} vector libm functions: {', '.join(vec) or 'none'}")
    # the m-independent part of a stage: leader-only runs
    from chainsym.runtime.engines import make_engine
    from chainsym.runtime.simulate import globals_vector
    spec = ctx.spec(10)
    L = cases.layout(ctx.art, "kinematic")
    glob = globals_vector(spec, L, np.asarray(ctx.delta, dtype=float))
    per_step = []
    steps = 20000 if ctx.args.quick else 100000
    for art in (ctx.art, ctx.art_fast):
        eng = make_engine(art, "kinematic", L, cases.leader_only_graph(), np.zeros((0, L.nc)),
                          glob, 1e-3)
        sd, mx = np.array(spec.leader.init, float), np.zeros(L.n)
        args = (np.zeros((0, L.ns)), sd, np.zeros((0, L.nout)), np.zeros(2 * L.n), mx)
        xs = []
        for _ in range(5):
            t0 = time.perf_counter()
            eng.run(0, steps, *args)
            xs.append((time.perf_counter() - t0) / steps * 1e9)
        per_step.append(stats(xs))
    log(f"leader-only step (m = 0): {per_step[0]['median']:.0f} ns strict, "
        f"{per_step[1]['median']:.0f} ns -ffast-math")
    res["diagnose"] = {"kernel_libm_calls": calls, "hoisted_terms": kern.nh,
                       "cache_k1": kern.nk1, "fast_vector_libm": vec,
                       "hand_c_libm_calls_per_agent_stage": {"sin": 2, "cos": 2, "sqrt": 3},
                       "leader_only_ns_per_step": {"strict": per_step[0],
                                                   "fast": per_step[1]},
                       "fast_kernels": fman.kernel("kinematic").to_dict()}

