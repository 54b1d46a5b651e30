"""The timing helpers of every part, in one place: the run's clock and time budget, medians
with min-max over repeats, ratios formed per round against a baseline measured in the same
run, the interleaved (round-robin) measurement of ns per agent-step, and the machine's load
and memory readings."""

from __future__ import annotations

import os
import resource
import statistics
import time
from pathlib import Path

T_START = time.perf_counter()
BUDGET_S = 570.0          # `make bench` must finish in 10 minutes; keep a margin


def elapsed() -> float:
    return time.perf_counter() - T_START


def log(msg: str) -> None:
    print(f"[{elapsed():6.1f}s] {msg}", flush=True)


def rss_mb() -> float:
    """Peak resident set of this process image in MB: VmHWM from /proc/self/status (reset at
    exec, unlike ru_maxrss, which Linux carries over from the parent across fork + exec)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def load_snapshot() -> dict:
    """1-minute load average and runnable tasks: the machine is shared, so say how busy."""
    snap = {"loadavg1": os.getloadavg()[0]}
    try:
        for line in Path("/proc/stat").read_text().splitlines():
            if line.startswith("procs_running"):
                snap["procs_running"] = int(line.split()[1])
    except OSError:
        pass
    return snap


def cpu_snapshot() -> dict:
    """The host's busy CPU seconds (all processes, /proc/stat) and this process's own CPU
    seconds (its threads and its waited-for children), for others_cores()."""
    snap = {"t": time.perf_counter()}
    try:
        f = [int(x) for x in Path("/proc/stat").read_text().splitlines()[0].split()[1:]]
        hz = os.sysconf("SC_CLK_TCK")
        snap["busy_s"] = (sum(f) - f[3] - f[4]) / hz       # all but idle and iowait
    except (OSError, ValueError, IndexError):
        pass
    own = [resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
    snap["own_s"] = sum(r.ru_utime + r.ru_stime for r in own)
    return snap


def others_cores(a: dict, b: dict) -> float | None:
    """Cores other processes kept busy on average between two cpu_snapshot()s (the host
    is shared: 1.0 on a 2-core machine means the benchmark had one core to itself)."""
    if "busy_s" not in a or "busy_s" not in b or b["t"] <= a["t"]:
        return None
    return max(0.0, (b["busy_s"] - a["busy_s"]) - (b["own_s"] - a["own_s"])) / (b["t"] - a["t"])


def stats(xs) -> dict:
    """median, min, max and count of a list of samples."""
    xs = [float(x) for x in xs]
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def ratios(xs, base) -> dict:
    """stats of xs[i] / base[i]: per-round ratios, each against the baseline timed in the
    same round (so the host's drift cancels)."""
    return stats([x / b for x, b in zip(xs, base)])


def median(xs) -> float:
    return statistics.median(xs)


# ---- ns per agent-step, interleaved

SLOW = ("b", "c")         # Python-driven implementations: fewer steps of their own


def _is_slow(key: str) -> bool:
    return key.split("-")[0] in SLOW


def calibrate(im, target_s: float, nmax: int) -> int:
    """Steps per call so that one call takes about target_s (at most nmax)."""
    n = 1
    while True:
        im.reset()
        t0 = time.perf_counter()
        im.run(n)
        t = time.perf_counter() - t0
        if t >= 0.25 * target_s or n >= nmax:
            break
        n = min(nmax, max(n + 1, int(n * 0.3 * target_s / max(t, 1e-6))))
    return max(1, min(nmax, int(target_s * n / max(t, 1e-9))))


def measure_round_robin(impls: dict, m: int, repeats: int, target_s: float,
                        ref: str = "a", horizon_max: int = 5000):
    """ns per agent-step, interleaved: every round times each implementation once, so the
    host's drift hits all alike and per-round ratios are meaningful. The compiled ones all
    advance the same N steps from the same initial state (N calibrated on `ref`, at most
    horizon_max), repeated `inner` times per sample to fill about target_s; the Python-driven
    ones (b, c) take fewer steps of their own."""
    # at least 20 steps per call: a simulation records a sample every record_every steps
    # (20 in the paper spec), and the compiled engine evaluates the outputs once per call
    N = max(min(20, horizon_max), calibrate(impls[ref], target_s, horizon_max))
    plan = {}
    for k, im in impls.items():
        if _is_slow(k):
            plan[k] = (calibrate(im, target_s, N), 1)
        else:
            im.reset()
            t0 = time.perf_counter()
            im.run(N)
            t = time.perf_counter() - t0
            plan[k] = (N, max(1, int(round(target_s / max(t, 1e-9)))))
    samples = {k: [] for k in impls}
    floor_n = min(20, horizon_max)
    for _ in range(repeats):
        for k, im in impls.items():
            n, inner = plan[k]
            tot = 0.0
            for _ in range(inner):
                im.reset()
                t0 = time.perf_counter()
                im.run(n)
                tot += time.perf_counter() - t0
            samples[k].append(tot / (inner * n * m) * 1e9)
            if tot > 10 * target_s:
                # a pathological sample (seen: OpenMP barriers while another process holds
                # the second core): to protect the time budget the later rounds time it
                # with one call of fewer steps (at least 20), so that its figure stays a
                # median over every round
                n2 = max(floor_n, min(n, int(n * 2 * target_s / tot)))
                plan[k] = (n2, 1)
                log(f"  {k}: one sample took {tot:.1f}s (> 10x the target); later rounds "
                    f"{n2} steps x 1 call")
    return plan, samples


def summarise(samples: dict, plan: dict, base="e-scalar", second="e-simd") -> dict:
    """Per implementation: steps per call, stats of ns/agent-step, the raw samples, and the
    per-round ratios against ``base`` (key ratio_vs_e_scalar) and ``second`` (ratio_vs_e_simd)
    when measured. steps_per_call is the last round's (see measure_round_robin)."""
    row = {}
    for k, xs in samples.items():
        d = {"steps_per_call": plan[k][0], "calls_per_sample": plan[k][1],
             "ns_per_agent_step": stats(xs), "samples": xs,
             "ratio_vs_e_scalar": ratios(xs, samples[base])}
        if second in samples:
            d["ratio_vs_e_simd"] = ratios(xs, samples[second])
        row[k] = d
    return row
