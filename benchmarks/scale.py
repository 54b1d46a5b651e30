"""Set-up time and peak memory of whole `chainsym simulate` runs against m.

The case (benchmarks/chained3-count.yaml): form B, n = 3, a counted team on a ring, 20 steps
of dt = 1 ms recorded at the start and the end, the kinematic law, `--threads 2
--no-plots`. One subprocess per m (1,000, 10,000, 100,000; 1,000,000 with --big), and one at
m = 10 for what does not depend on m (interpreter, imports, cache hit).

* wall: the whole process, from fork to exit (os.wait4 in a small launcher process);
* loop: summary.json's wall_time_s (the engine loop with the recording of samples);
* set-up = wall - loop: imports, the Spec (count team, graph), the cache hit, constants,
  the engine, the leader pre-pass, the summary and writing the results;
* peak RSS: ru_maxrss of the run's own process. It is measured by a launcher that is itself
  a fresh, small Python (-S): Linux records the pre-exec image's high-water mark into the
  child's ru_maxrss, so a child forked straight from this (large) benchmark process would
  report at least this process's size;
* the formula: what the run's arrays need (state, constants, CSR graph, the driver's work
  array CS_WORK, the outputs, the recorded samples), from the artifact's layout and kernel
  sizes; and per agent: (peak(m) - peak(10)) / m against formula / m.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from .context import Ctx
from .timing import BUDGET_S, elapsed, log

HERE = Path(__file__).resolve().parent
CASE = HERE / "chained3-count.yaml"
THREADS = 2
BASE_M = 10

# fork + exec + wait4 from a small process: the child's ru_maxrss is its own (see above)
LAUNCH = r"""
import json, os, sys, time
cmd, log = json.loads(sys.argv[1]), sys.argv[2]
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    try:
        fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.execv(cmd[0], cmd)
    finally:
        os._exit(127)
_, status, ru = os.wait4(pid, 0)
print(json.dumps({"wall_s": time.perf_counter() - t0, "exit": os.waitstatus_to_exitcode(status),
                  "maxrss_kb": ru.ru_maxrss, "user_s": ru.ru_utime, "sys_s": ru.ru_stime}))
"""


def case_text(m: int) -> str:
    d = yaml.safe_load(CASE.read_text())
    d["team"]["count"] = int(m)
    return yaml.safe_dump(d, sort_keys=False)


def formula(art, spec, m: int) -> dict:
    """Bytes the run's arrays need at m agents (kinematic law of the case's artifact)."""
    L = art.manifest.layout("kinematic")
    k = art.manifest.kernel("kinematic")
    n = spec.n
    sim = spec.simulation
    samples = sim.steps // sim.record_every + 1
    size = {part: dict(L.entries(part)) for part in ("state", "consts", "out")}
    rec = sum(size[part][entry] for _, part, entry in L.recorded())
    nnz = 2 * m if m >= 3 else (m if m == 2 else 0)      # the ring, undirected
    work_per_agent = 3 * L.ns + 4 * n + k.nk1 + k.nk2 + k.nq + L.nout
    links = nnz // 2                                      # the spec's undirected links
    dim = len(spec.model.configuration) if spec.form == "A" else n
    # the terms of docs/performance.md ("Memory")
    terms = {
        "spec_states": m * dim * 8,                            # the team's initial states
        "state": m * L.ns * 8,
        "consts": 2 * m * L.nc * 8,                            # C and the driver's copy
        "spec_links": 24 * links,                              # Edges: src, dst, w
        "graph_csr": (m + 1) * 8 + nnz * 16 + m * 8,           # rowptr, col + w, b
        "work": (m * work_per_agent + 1) * 8,                  # the driver's CS_WORK
        "outputs": m * L.nout * 8,
        "recorded": samples * m * rec * 8,
    }
    return {"terms": terms, "total": sum(terms.values()), "ns": L.ns, "nc": L.nc,
            "nout": L.nout, "work_per_agent": work_per_agent, "recorded_per_sample": rec,
            "samples": samples, "nnz": nnz}


def run_one(m: int, tmp: Path, root: Path, timeout: float) -> dict:
    spec_path = tmp / f"case-{m}.yaml"
    spec_path.write_text(case_text(m))
    outdir = tmp / f"out-{m}"
    cmd = [sys.executable, "-m", "chainsym", "simulate", str(spec_path), "--threads",
           str(THREADS), "--no-plots", "--quiet", "--out", str(outdir)]
    env = dict(os.environ, CHAINSYM_GENERATED=str(root))
    r = subprocess.run([sys.executable, "-S", "-c", LAUNCH, json.dumps(cmd),
                        str(tmp / f"log-{m}.txt")], capture_output=True, text=True,
                       timeout=timeout, env=env, cwd=str(HERE.parent))
    if r.returncode != 0:
        raise RuntimeError(f"launcher failed: {r.stderr[-2000:]}")
    lr = json.loads(r.stdout.strip().splitlines()[-1])
    text = (tmp / f"log-{m}.txt").read_text()
    if lr["exit"] != 0:
        raise RuntimeError(f"chainsym simulate at m={m} exited {lr['exit']}:\n{text[-2000:]}")
    summ = json.loads((outdir / "summary.json").read_text())
    loop = float(summ["wall_time_s"])
    return {"m": m, "wall_s": lr["wall_s"], "loop_s": loop, "setup_s": lr["wall_s"] - loop,
            "peak_rss_mb": lr["maxrss_kb"] / 1024.0, "user_s": lr["user_s"],
            "sys_s": lr["sys_s"], "steps": summ["steps"], "complete": summ["complete"],
            "threads": summ["threads"],
            "loop_ns_per_agent_step": loop / (m * max(1, summ["steps"])) * 1e9,
            "last_line": text.strip().splitlines()[-1] if text.strip() else ""}


def part_scale(ctx: Ctx, res: dict) -> None:
    from chainsym.pipeline import build, load_spec
    a = ctx.args
    ms = [1000, 10000] if a.quick else [1000, 10000, 100000]
    if getattr(a, "big", False):
        ms.append(1_000_000)
    # the artifact first, in this process: every child run is a cache hit
    spec10 = load_spec(case_text(BASE_M))
    t0 = time.perf_counter()
    art = build(spec10, root=ctx.root)
    log(f"scale: artifact {art.path.name} ({'hit' if art.hit else 'built'} in "
        f"{time.perf_counter() - t0:.1f}s)")
    runs = []
    with tempfile.TemporaryDirectory(prefix="chainsym-scale-") as tmp:
        tmp = Path(tmp)
        base = run_one(BASE_M, tmp, ctx.root, 300)
        log(f"scale m={BASE_M}: wall {base['wall_s']:.2f}s (loop {base['loop_s']:.3f}s), "
            f"peak RSS {base['peak_rss_mb']:.0f} MB")
        for m in ms:
            last = runs[-1] if runs else base
            # set-up has been seen to grow faster than m: budget on a x(m/m_prev)^1.5 guess
            guess = last["wall_s"] * (m / last["m"]) ** 1.5
            if m < 1_000_000 and elapsed() + guess > BUDGET_S and runs:
                log(f"scale: skipping m={m} (time budget; ~{guess:.0f}s expected)")
                continue
            r = run_one(m, tmp, ctx.root, 3600 if m >= 1_000_000 else 900)
            f = formula(art, spec10, m)
            r["formula"] = f
            r["formula_mb"] = f["total"] / 2**20
            r["peak_over_formula"] = r["peak_rss_mb"] / r["formula_mb"]
            r["bytes_per_agent"] = (r["peak_rss_mb"] - base["peak_rss_mb"]) * 2**20 / m
            r["formula_bytes_per_agent"] = f["total"] / m
            r["setup_us_per_agent"] = (r["setup_s"] - base["setup_s"]) / m * 1e6
            runs.append(r)
            log(f"scale m={m:>9,}: wall {r['wall_s']:.2f}s = set-up {r['setup_s']:.2f}s + loop "
                f"{r['loop_s']:.3f}s ({r['loop_ns_per_agent_step']:.0f} ns/agent-step); "
                f"peak RSS {r['peak_rss_mb']:.0f} MB, formula {r['formula_mb']:.1f} MB; "
                f"{r['bytes_per_agent']:.0f} B/agent over m={BASE_M} (formula "
                f"{r['formula_bytes_per_agent']:.0f})")
    res["scale"] = {"case": CASE.name, "threads": THREADS, "base": base, "runs": runs,
                    "method": "one `chainsym simulate --threads 2 --no-plots` subprocess per m "
                              "through a small launcher (fork + exec + wait4): wall = the "
                              "process, loop = summary.json wall_time_s, set-up = wall - loop, "
                              "peak RSS = the process's ru_maxrss"}
