"""Parts 5 and 6 of the benchmark, each measured in fresh subprocesses (``run.py --child``):
codegen (chainsym's cold build per m, its warm cache hits, the hand C's compile) and memory
(peak RSS per implementation and m)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from . import cases
from .timing import BUDGET_S, elapsed, log, rss_mb, stats

if TYPE_CHECKING:
    from .context import Ctx

# the children import only what they measure: handc, npkin and chainsym on first use
HERE = Path(__file__).resolve().parent
RUN = HERE / "run.py"


def child_cold(m: int, root: str) -> dict:
    t0 = time.perf_counter()
    import chainsym.artifacts.cache  # noqa: F401  (what build() imports on first use)
    from chainsym.pipeline import build
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    spec = cases.make_spec(m, t_final=1.0, record_every=1000)
    t_spec = time.perf_counter() - t0
    t0 = time.perf_counter()
    art = build(spec, root=root, force=True)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    art2 = build(spec, root=root)
    t_warm = time.perf_counter() - t0
    return {"m": m, "import_s": t_import, "spec_s": t_spec, "generate_cold_s": t_gen,
            "generate_warm_s": t_warm, "warm_hit": art2.hit, "key": art.manifest.key,
            "stage_times": dict(art.manifest.times), "dir": art.path.name}


def run_child(argv: list[str], timeout: float = 300) -> dict:
    cmd = [sys.executable, str(RUN), *argv]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                       cwd=str(cases.ROOT))
    if r.returncode != 0:
        raise RuntimeError(f"child {argv} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def part_codegen(ctx: Ctx, res: dict) -> None:
    from chainsym.pipeline import build

    from . import handc
    a = ctx.args
    ms = [10] if a.quick else [10, 100, 1000, 10000, 100000]
    cold = []
    with tempfile.TemporaryDirectory(prefix="chainsym-bench-") as tmp:
        for m in ms:
            if elapsed() > BUDGET_S * 0.8 and cold:
                log(f"codegen cold: skipping m={m} (time budget)")
                continue
            r = run_child(["--child", "cold", "--m", str(m), "--root", tmp])
            cold.append(r)
            log(f"codegen cold m={m}: generate {r['generate_cold_s']:.2f}s (derive "
                f"{r['stage_times']['derive_s']:.2f}, emit {r['stage_times']['emit_s']:.2f}, "
                f"compile {r['stage_times']['compile_s']:.2f}); import {r['import_s']:.2f}s, "
                f"spec {r['spec_s']:.2f}s; artifact {r['dir']}")
    keys = {r["key"] for r in cold}
    # warm: cache hits in this process, every m, repeats
    warm = {}
    paths = set()
    rebuilt = []
    for m in ([10, 1000] if a.quick else [10, 100, 1000, 10000, 100000]):
        spec = ctx.spec(m)
        art = build(spec, root=ctx.root)          # prime: a miss only if chainsym's code
        if not art.hit:                           # changed since set-up (shared checkout)
            rebuilt.append(m)
        xs = []
        for _ in range(5):
            t0 = time.perf_counter()
            art = build(spec, root=ctx.root)
            xs.append(time.perf_counter() - t0)
            if not art.hit:
                raise SystemExit("warm generate was not a cache hit")
        paths.add(str(art.path))
        warm[str(m)] = stats(xs)
    if rebuilt:
        log(f"codegen warm: chainsym's code changed during the run; rebuilt once at m={rebuilt}")
    # hand C cold compile (scalar), same run, for the ratio column
    with tempfile.TemporaryDirectory(prefix="handc-") as tmp:
        hc = [handc.build("scalar", Path(tmp) / str(i))[1] for i in range(3)]
    res["codegen"] = {
        "cold": cold, "cold_s": stats([r["generate_cold_s"] for r in cold]),
        "one_key_for_all_m": len(keys) == 1, "keys": sorted(keys),
        "warm_s": warm, "warm_one_artifact_for_all_m": len(paths) == 1,
        "warm_rebuilt_at_m": rebuilt,
        "warm_paths": sorted(paths), "handc_compile_s": stats(hc),
    }
    log(f"codegen: one artifact for every m: cold keys {len(keys)}, warm paths {len(paths)}")


def child_mem(impl: str, m: int, delta: list[float]) -> dict:
    """Peak RSS of one implementation at m agents: set-up and 2 RK4 steps in a fresh process."""
    if impl == "a":
        import chainsym.artifacts.cache  # noqa: F401  (what build() imports on first use)
        from chainsym.pipeline import build
    elif impl == "c":
        from . import npkin
    else:
        from . import handc
    base = rss_mb()
    t0 = time.perf_counter()
    if impl == "a":
        spec = cases.make_spec(m, delta=delta, t_final=1.0, record_every=1000)
        art = build(spec)
        after_inputs = rss_mb()
        cr = cases.ChainsymRun(spec, art, "kinematic", delta)
        ok = cr.run(0, 2).status == 0
    else:
        case = cases.ring_case(m, delta)
        after_inputs = rss_mb()
        if impl == "c":
            nk = npkin.NumpyKinematic(case)
            nk.run(0, 2, 1e-3)
            ok = bool(np.all(np.isfinite(nk.S)))
        else:
            lib = handc.build("scalar", HERE / ".build")[0]
            h = handc.HandC(lib, case, 1e-3)
            ok = h.run(0, 2) == 0
    return {"impl": impl, "m": m, "baseline_mb": base, "after_inputs_mb": after_inputs,
            "peak_mb": rss_mb(), "ok": ok, "s": time.perf_counter() - t0}


def part_memory(ctx: Ctx, res: dict) -> None:
    a = ctx.args
    ms = [10, 1000] if a.quick else [10, 100, 1000, 10000, 100000]
    out = []
    dl = ",".join(repr(float(v)) for v in ctx.delta)
    env_root = str(ctx.root)
    for m in ms:
        for impl in ("a", "c", "e"):
            r = run_child(["--child", "mem", "--impl", impl, "--m", str(m), "--delta", dl,
                           "--root", env_root])
            r["delta_mb"] = r["peak_mb"] - r["baseline_mb"]
            out.append(r)
        log(f"memory m={m}: " + ", ".join(
            f"{r['impl']} peak {r['peak_mb']:.0f} MB (+{r['delta_mb']:.1f})"
            for r in out if r["m"] == m))
    res["memory"] = {"method": "one subprocess per (implementation, m): peak RSS (VmHWM) after "
                               "set-up + 2 RK4 steps, and its increase over the peak after the "
                               "imports; (a) includes building the Spec (YAML, schema, agents)",
                     "runs": out}
