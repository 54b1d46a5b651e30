#!/usr/bin/env python
"""chainsym performance benchmark (issue 5): one run measures, side by side,

  (a)  chainsym compiled: CompiledEngine.run, many RK4 steps per call (strict build; also the
       -ffast-math build as (a-fast), and threads=2 as (a-2thr))
  (b)  chainsym vm: VMEngine (CasADi interpreter, one call per RK4 step of the whole team)
  (c)  NumPy: vectorised RK4 of the same closed loop (benchmarks/npkin.py)
  (d)  SciPy solve_ivp (RK45, DOP853) with the NumPy right-hand side (time-to-solution)
  (e)  hand-written C (benchmarks/handc/kinematic.c) through ctypes: scalar (strict),
       simd (-ffast-math + libmvec), omp (simd + 2 threads)

and prints ONE table of figures with their ratios against (e)-scalar measured in the same
run; writes benchmarks/results.json. `--quick` is a ~1-minute smoke run (and a self-check:
the correctness gate runs first and fails loudly). See benchmarks/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import numpy as np  # noqa: E402

import common  # noqa: E402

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


def stats(xs):
    xs = [float(x) for x in xs]
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


# ============================================================================ machine info

def machine_info() -> dict:
    import casadi
    import scipy
    import sympy
    import chainsym
    import handc
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                f = line.split(":", 1)[1].split()
                flags = " ".join(x for x in ("avx2", "fma", "avx512f") if x in f)
                break
    except OSError:
        pass
    from chainsym.artifacts.compiler import find_compiler
    comp = find_compiler()
    return {
        "nproc": os.cpu_count(),
        "cpu_model": cpu,
        "cpu_simd": flags,
        "compiler": handc.compiler_version(),
        "compiler_target": comp.target,
        "openmp": comp.openmp,
        "python": platform.python_version(),
        "numpy": np.__version__, "scipy": scipy.__version__, "casadi": casadi.__version__,
        "sympy": sympy.__version__, "chainsym": chainsym.__version__,
        "platform": platform.platform(),
        "loadavg_start": os.getloadavg(),
    }


# ============================================================================ set-up

class Ctx:
    """Artifacts, hand-C libraries and the fixed delta shared by every part."""

    def __init__(self, args):
        from chainsym.artifacts.cache import default_root, generate
        import handc
        self.args = args
        self.root = Path(args.root) if args.root else default_root()
        if not self.root.is_absolute():
            self.root = common.ROOT / self.root
        spec10 = common.make_spec(10, t_final=1.0, record_every=1000)
        self.gen_times = {}
        t0 = time.perf_counter()
        self.art = generate(spec10, root=self.root)
        self.gen_times["compiled"] = (time.perf_counter() - t0, self.art.hit)
        t0 = time.perf_counter()
        self.art_fast = generate(spec10, root=self.root, fast_math=True)
        self.gen_times["compiled_fast"] = (time.perf_counter() - t0, self.art_fast.hit)
        t0 = time.perf_counter()
        self.art_vm = generate(spec10, root=self.root, backend="vm")
        self.gen_times["vm"] = (time.perf_counter() - t0, self.art_vm.hit)
        self.delta = common.leader_delta(self.art)
        self.build_dir = HERE / ".build"
        self.libs, self.lib_cmds = {}, {}
        for v in handc.VARIANTS:
            lib, _, cmd = handc.build(v, self.build_dir)
            self.libs[v], self.lib_cmds[v] = lib, " ".join(cmd)
        self.libmvec = handc.uses_libmvec(self.libs["simd"])
        if not self.libmvec:
            log("WARNING: the simd hand-C build does not call libmvec (_ZGV* symbols)")

    def spec(self, m, law="kinematic", graph=None):
        d = common.team_dict(m, graph=graph or self.args.graph, law=law, delta=self.delta,
                             t_final=1.0, record_every=1000)
        if law != "kinematic":
            # the adaptive law diverges within ~10 steps from the +-2 m box (MATH.md 9:
            # Gamma against a fast transient); the dynamic laws start from a +-1 m box
            d["team"]["initial"]["box"] = [[-1, 1], [-1, 1], [-0.5, 0.5]]
        import yaml
        from chainsym.specfile import load_spec_text
        return load_spec_text(yaml.safe_dump(d), source="<benchmark>")

    def engine(self, spec, law="kinematic", backend="compiled", threads=1, fast=False):
        from impls import EngineImpl
        art = {"compiled": self.art_fast if fast else self.art, "vm": self.art_vm}[backend]
        return EngineImpl(common.ChainsymRun(spec, art, law, self.delta, threads=threads))

    def hand(self, case, variant="scalar", threads=1, dt=1e-3):
        import handc
        from impls import HandImpl
        return HandImpl(handc.HandC(self.libs[variant], case, dt, threads=threads))

    def numpy(self, case, dt=1e-3):
        import npkin
        from impls import NumpyImpl
        return NumpyImpl(npkin.NumpyKinematic(case), dt)


# ============================================================================ 1. correctness

def part_correctness(ctx: Ctx, res: dict) -> None:
    """(b), (c), (e) against (a) after 100 steps: strict builds to 1e-9 relative."""
    steps, m = 100, 300        # m > 256: the driver's OpenMP path is taken with threads=2
    out = {}
    failures = []
    for graph in ("ring", "random"):
        spec = ctx.spec(m, graph=graph)
        case = common.case_from_spec(spec, ctx.delta)
        if graph == "ring":
            alt = common.ring_case(m, ctx.delta)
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
        moved = common.rel_err(case.S0, ref)
        tol = {"b": 1e-9, "c": 1e-9, "e-scalar": 1e-9, "a-2thr": 1e-9,
               "a-fast": 1e-6, "e-simd": 1e-6, "e-omp2": 1e-6}
        row = {"moved_rel": moved}
        for k in tol:
            if k not in states:
                continue
            err = common.rel_err(states[k], ref)
            row[k] = err
            if not err <= tol[k]:
                failures.append(f"{graph}: ({k}) differs from (a) by {err:.3g} relative after "
                                f"{steps} steps (tolerance {tol[k]:g})")
        out[graph] = row
        log(f"correctness {graph} m={m}, {steps} steps: state moved {moved:.3g} (rel); "
            + ", ".join(f"{k} {v:.1e}" for k, v in row.items() if k != "moved_rel"))
    if moved < 1e-3:
        failures.append("the state barely moved; the comparison would be vacuous")
    res["correctness"] = {"steps": steps, "m": m, "relative_max_error_vs_a": out,
                          "tolerance_strict": 1e-9, "tolerance_fast_math": 1e-6}
    if failures:
        for f in failures:
            print("CORRECTNESS FAILURE:", f, file=sys.stderr)
        raise SystemExit(2)


# ============================================================================ 2. per agent-step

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
    dropped = set()
    for _ in range(repeats):
        for k, im in impls.items():
            if k in dropped:
                continue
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
                # the second core); stop repeating it to protect the time budget
                dropped.add(k)
                log(f"  {k}: one sample took {tot:.1f}s (> 10x the target); not repeated")
    return plan, samples


def summarise(samples: dict, plan: dict, base="e-scalar") -> dict:
    row = {}
    for k, xs in samples.items():
        ratios = [x / b for x, b in zip(xs, samples[base])]       # same-round pairs
        d = {"steps_per_call": plan[k][0], "calls_per_sample": plan[k][1],
             "ns_per_agent_step": stats(xs), "samples": xs, "ratio_vs_e_scalar": stats(ratios)}
        if "e-simd" in samples:
            d["ratio_vs_e_simd"] = stats([x / b for x, b in zip(xs, samples["e-simd"])])
        row[k] = d
    return row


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
        case = common.case_from_spec(spec, ctx.delta)
        impls = {"e-scalar": ctx.hand(case, "scalar"), "e-simd": ctx.hand(case, "simd"),
                 "a": ctx.engine(spec), "a-fast": ctx.engine(spec, fast=True)}
        if m <= 10000:
            impls["c"] = ctx.numpy(case)
            if m <= (1000 if a.quick else 10000):
                impls["b"] = ctx.engine(spec, backend="vm")
        if m >= 10000:
            impls["a-2thr"] = ctx.engine(spec, threads=2)
            impls["e-omp2"] = ctx.hand(case, "omp", threads=2)
        for law in ("adaptive", "robust"):
            if a.quick and m > 1000:
                continue
            sl = ctx.spec(m, law=law)
            impls[f"a-{law}"] = ctx.engine(sl, law=law)
            if m <= 100:
                impls[f"b-{law}"] = ctx.engine(sl, law=law, backend="vm")
        plan, samples = measure_round_robin(impls, m, repeats, target)
        row = summarise(samples, plan)
        out[str(m)] = {"spec_build_s": spec_s, "impls": row,
                       "wall_s": time.perf_counter() - t_m}
        log(f"m={m:>6}: " + ", ".join(f"{k} {row[k]['ns_per_agent_step']['median']:.0f}"
                                      for k in row) + " ns/agent-step")
    res["per_agent_step"] = {"repeats": repeats, "target_s_per_sample": target,
                             "dt": 1e-3, "graph": a.graph, "by_m": out}


# ============================================================================ 2b. diagnose

def part_diagnose(ctx: Ctx, res: dict) -> None:
    """What the generated hot loop is made of (benchmarks/diagnose.py)."""
    import diagnose
    import numpy as np
    man, fman = ctx.art.manifest, ctx.art_fast.manifest
    kern = man.kernel("kinematic")
    calls = diagnose.kernel_calls(ctx.art.path / kern.source)
    log("libm calls per agent in the kinematic kernels: " + "; ".join(
        f"{k}: {v}" for k, v in calls.items() if k != "cs_glob")
        + f"; once per stage (cs_glob: leader + {kern.nh} hoisted terms): "
        + str(calls.get("cs_glob")))
    vec = diagnose.vector_libm(ctx.art_fast.library)
    log(f"-ffast-math build calls {len(vec)} vector libm functions: {', '.join(vec) or 'none'}")
    # the m-independent part of a stage: leader-only runs
    from chainsym.runtime.engine import CompiledEngine
    from chainsym.runtime.simulate import _empty_graph
    spec = ctx.spec(10)
    L = man.layout("kinematic")
    glob = np.zeros(L.ng)
    glob[0], glob[1] = spec.controller.decay, spec.controller.floor
    glob[2:2 + spec.n] = ctx.delta
    per_step = []
    steps = 20000 if ctx.args.quick else 100000
    for art in (ctx.art, ctx.art_fast):
        eng = CompiledEngine(art, "kinematic", L, _empty_graph(), np.zeros((0, L.nc)), glob,
                             1e-3)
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


# ============================================================================ 3. time to solution

def part_tts(ctx: Ctx, res: dict) -> None:
    """Paper scenario (5 robots) to t = 20 s: max state error at t = 0, 0.02, ..., 20 against
    a fine RK4 reference; (a) picks the largest dt and (d) the loosest rtol that reach the
    target; both are then timed (repeats)."""
    from scipy.integrate import solve_ivp
    from chainsym.runtime.simulate import simulate
    import npkin
    a = ctx.args
    target = 1e-4 if a.quick else 1e-6
    repeats = 1 if a.quick else 5
    T, rec_dt = 20.0, 0.02
    nsamp = int(round(T / rec_dt))
    tk = np.linspace(0.0, T, nsamp + 1)

    def spec_dt(dt):
        return common.make_spec(None, delta=ctx.delta, dt=dt,
                                record_every=int(round(rec_dt / dt)))

    def engine_traj(dt, threads=1):
        """The recorded loop of chainsym.runtime.simulate without its extras: one engine
        call per recorded sample. None when the run stops (non-finite state)."""
        sp = spec_dt(dt)
        cr = common.ChainsymRun(sp, ctx.art, "kinematic", ctx.delta, threads=threads)
        rec = int(round(rec_dt / dt))
        traj = np.empty((nsamp + 1, sp.m, 4))
        traj[0] = cr.kin_state()
        t0 = time.perf_counter()
        for k in range(nsamp):
            r = cr.run(k * rec, rec)
            if r.status != 0:
                return None, time.perf_counter() - t0
            traj[k + 1] = cr.kin_state()
        return traj, time.perf_counter() - t0

    def simulate_traj(dt):
        sp = spec_dt(dt)
        t0 = time.perf_counter()
        r = simulate(sp, "kinematic", artifact=ctx.art)
        w = time.perf_counter() - t0
        if not r.complete:
            raise RuntimeError(f"simulate failed at dt={dt}: {r.reason}")
        return np.concatenate([r.data["q"], r.data["beta"]], axis=2), w

    def hand_traj(dt, variant="scalar"):
        case = common.case_from_spec(spec_dt(dt), ctx.delta)
        import handc
        h = handc.HandC(ctx.libs[variant], case, dt)
        rec = int(round(rec_dt / dt))
        traj = np.empty((nsamp + 1, case.m, 4))
        traj[0] = h.state()
        t0 = time.perf_counter()
        for k in range(nsamp):
            h.run(k * rec, rec)
            traj[k + 1] = h.state()
        return traj, time.perf_counter() - t0

    t0 = time.perf_counter()
    dt_ref = 1.25e-4
    ref, _ = engine_traj(dt_ref)
    ref2, _ = engine_traj(2 * dt_ref)
    if ref is None or ref2 is None:
        raise SystemExit("the reference run did not complete")
    ref_err_est = float(np.max(np.abs(ref2 - ref))) / 15.0      # Richardson, RK4 order 4
    log(f"tts: reference RK4 dt={dt_ref:g}: estimated error {ref_err_est:.2g} "
        f"({time.perf_counter() - t0:.1f}s)")
    if ref_err_est > 0.05 * target:
        raise SystemExit(f"reference not accurate enough: {ref_err_est:.2g}")

    def err(tr):
        return float("inf") if tr is None else float(np.max(np.abs(tr - ref)))

    # (a): the largest dt on a ladder whose record interval is a whole number of steps
    ladder = [rec_dt / k for k in (5, 8, 10, 16, 20, 25, 32, 40, 50, 64, 80)]
    ladder_a = []
    chosen_dt = None
    for dt in ladder:
        tr, w = engine_traj(dt)
        e = err(tr)
        ladder_a.append({"dt": dt, "max_error": e, "engine_s": w})
        if e <= target:
            chosen_dt = dt
            break
    if chosen_dt is None:
        raise SystemExit("no dt on the ladder reached the accuracy target")
    # (d): solve_ivp, rtol = atol: a decade ladder until the target is met, then two
    # bisections (in log rtol) between the last failing and the first passing rtol
    sp = spec_dt(1e-3)
    nk = npkin.NumpyKinematic(common.case_from_spec(sp, ctx.delta))
    m = sp.m

    def ivp(method, rtol):
        t0 = time.perf_counter()
        sol = solve_ivp(nk.rhs_flat, (0.0, T), nk.y0(), method=method, rtol=rtol, atol=rtol,
                        t_eval=tk)
        w = time.perf_counter() - t0
        if sol.status != 0:
            return None, w, sol.nfev
        Y = sol.y[:4 * m].reshape(4, m, -1).transpose(2, 1, 0)
        return err(Y), w, sol.nfev

    ivp_out = {}
    for method in ("RK45", "DOP853"):
        tried, chosen, prev = [], None, None

        def attempt(rt):
            e, w, nfev = ivp(method, rt)
            tried.append({"rtol": rt, "atol": rt, "max_error": e, "s": w, "nfev": nfev})
            return e is not None and e <= target

        for k in range(6 if a.quick else 4, 13):
            rt = 10.0 ** -k
            if attempt(rt):
                chosen = tried[-1]
                break
            prev = rt
            if elapsed() > BUDGET_S * 0.6:
                break
        if chosen is not None and prev is not None and not a.quick:
            lo, hi = chosen["rtol"], prev            # lo passes, hi fails
            for _ in range(2):
                mid = (lo * hi) ** 0.5
                if attempt(mid):
                    lo, chosen = mid, tried[-1]
                else:
                    hi = mid
        ivp_out[method] = {"ladder": tried, "chosen": chosen}
        if chosen:
            log(f"tts (d) {method}: loosest rtol=atol reaching {target:g}: {chosen['rtol']:.2g} "
                f"(error {chosen['max_error']:.2g}, nfev {chosen['nfev']}, {chosen['s']:.2f}s); "
                f"{len(tried)} tried")
        else:
            log(f"tts (d) {method}: no rtol reached the target")

    # timing: interleaved rounds over every chosen configuration
    errs = {}

    def keep(name, tr_w):
        tr, w = tr_w
        errs[name] = err(tr)
        return w

    runs = {"a-engine": lambda: keep("a-engine", engine_traj(chosen_dt)),
            "a-simulate": lambda: keep("a-simulate", simulate_traj(chosen_dt)),
            "e-scalar": lambda: keep("e-scalar", hand_traj(chosen_dt)),
            "e-simd": lambda: keep("e-simd", hand_traj(chosen_dt, "simd"))}
    for method, d in ivp_out.items():
        if d["chosen"]:
            runs[method] = (lambda mt=method, rt=d["chosen"]["rtol"]: ivp(mt, rt)[1])
    times = {k: [] for k in runs}
    for _ in range(repeats):
        for k, f in runs.items():
            times[k].append(f())
    for method, d in ivp_out.items():
        if d["chosen"]:
            d["s"], d["samples"] = stats(times[method]), times[method]
        else:
            d["s"], d["samples"] = None, []
    dm = [k for k in ivp_out if ivp_out[k]["chosen"]]
    best = min(dm, key=lambda k: statistics.median(times[k])) if dm else None
    speedup = {}
    if best:
        for k in ("a-engine", "a-simulate"):
            speedup[k] = stats([x / y for x, y in zip(times[best], times[k])])
    log(f"tts (a): dt={chosen_dt:g} (error {ladder_a[-1]['max_error']:.2g}): engine "
        f"{statistics.median(times['a-engine']):.3f}s, simulate() "
        f"{statistics.median(times['a-simulate']):.3f}s; hand C scalar "
        f"{statistics.median(times['e-scalar']):.3f}s (error {errs['e-scalar']:.2g})"
        + (f"; best (d) {best} {statistics.median(times[best]):.3f}s: speed-up "
           f"{speedup['a-engine']['median']:.1f}x (engine), "
           f"{speedup['a-simulate']['median']:.1f}x (simulate)" if best else ""))
    res["time_to_solution"] = {
        "scenario": "specs/paper-unicycle.yaml (5 robots, kinematic law), t = 0..20 s, "
                    "delta fixed to chainsym's auto value",
        "error": "max |state - reference| over X, Y, theta, beta, agents and t = 0, 0.02, ..., 20",
        "target": target, "repeats": repeats, "timing": "interleaved rounds",
        "reference": {"method": "RK4 (chainsym compiled)", "dt": dt_ref,
                      "richardson_error_estimate": ref_err_est},
        "a": {"ladder": ladder_a, "dt": chosen_dt, "steps": int(round(T / chosen_dt)),
              "max_error": ladder_a[-1]["max_error"], "engine_s": stats(times["a-engine"]),
              "engine_samples": times["a-engine"], "simulate_s": stats(times["a-simulate"]),
              "simulate_samples": times["a-simulate"],
              "simulate_max_error": errs["a-simulate"]},
        "e-scalar": {"dt": chosen_dt, "s": stats(times["e-scalar"]),
                     "samples": times["e-scalar"], "max_error": errs["e-scalar"]},
        "e-simd": {"dt": chosen_dt, "s": stats(times["e-simd"]), "samples": times["e-simd"],
                   "max_error": errs["e-simd"]},
        "d": ivp_out, "best_d": best, "speedup_best_d_over_a": speedup,
    }


# ============================================================================ 4. codegen

def child_cold(m: int, root: str) -> dict:
    t0 = time.perf_counter()
    from chainsym.artifacts.cache import generate
    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    spec = common.make_spec(m, t_final=1.0, record_every=1000)
    t_spec = time.perf_counter() - t0
    t0 = time.perf_counter()
    art = generate(spec, root=root, force=True)
    t_gen = time.perf_counter() - t0
    t0 = time.perf_counter()
    art2 = generate(spec, root=root)
    t_warm = time.perf_counter() - t0
    return {"m": m, "import_s": t_import, "spec_s": t_spec, "generate_cold_s": t_gen,
            "generate_warm_s": t_warm, "warm_hit": art2.hit, "key": art.manifest.key,
            "stage_times": dict(art.manifest.times), "dir": art.path.name}


def run_child(argv: list[str], timeout: float = 300) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), *argv]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                       cwd=str(common.ROOT))
    if r.returncode != 0:
        raise RuntimeError(f"child {argv} failed:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def part_codegen(ctx: Ctx, res: dict) -> None:
    from chainsym.artifacts.cache import generate
    import handc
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
        art = generate(spec, root=ctx.root)       # prime: a miss only if chainsym's code
        if not art.hit:                           # changed since set-up (shared checkout)
            rebuilt.append(m)
        xs = []
        for _ in range(5):
            t0 = time.perf_counter()
            art = generate(spec, root=ctx.root)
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


# ============================================================================ 5. memory

def child_mem(impl: str, m: int, delta: list[float]) -> dict:
    """Peak RSS of one implementation at m agents: set-up and 2 RK4 steps in a fresh process."""
    if impl == "a":
        from chainsym.artifacts.cache import generate
    elif impl == "c":
        import npkin
    else:
        import handc
    base = rss_mb()
    t0 = time.perf_counter()
    if impl == "a":
        spec = common.make_spec(m, delta=delta, t_final=1.0, record_every=1000)
        art = generate(spec)
        after_inputs = rss_mb()
        cr = common.ChainsymRun(spec, art, "kinematic", delta)
        ok = cr.run(0, 2).status == 0
    else:
        case = common.ring_case(m, delta)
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


# ============================================================================ 6. 100k x 1000

def part_big(ctx: Ctx, res: dict) -> None:
    from chainsym.runtime.simulate import simulate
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
    spec = ctx.spec(m).with_simulation(t_final=steps * 1e-3,
                                       record_every=max(1, steps // 4))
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
                      "engine_wall_s": r.summary["wall_time_s"], "complete": r.complete,
                      "finite": bool(np.all(np.isfinite(r.data["x"]))),
                      "ns_per_agent_step": r.summary["wall_time_s"] / (m * steps) * 1e9,
                      "max_final_x_error": r.summary["max_final_x_error"]}
    b = res["big"]
    log(f"100k x {steps} via {b['via']} (threads={threads}): {wall:.1f}s (loop {b['engine_wall_s']:.1f}s,"
        f" {b['ns_per_agent_step']:.0f} ns/agent-step), complete={b['complete']}, "
        f"finite={b['finite']}")


# ============================================================================ the table

def build_table(res: dict) -> list[dict]:
    rows = []

    def add(fig, m, st, unit, ratio=None, target="", met=None, note=""):
        rows.append({"figure": fig, "m": m, "median": st["median"] if st else None,
                     "min": st["min"] if st else None, "max": st["max"] if st else None,
                     "unit": unit, "ratio": ratio, "target": target, "met": met,
                     "note": note})

    labels = {
        "a": "(a) chainsym compiled, strict", "a-fast": "(a) chainsym compiled, -ffast-math",
        "a-2thr": "(a) chainsym compiled, 2 threads", "b": "(b) chainsym vm",
        "c": "(c) NumPy RK4", "e-scalar": "(e) hand C scalar (baseline)",
        "e-simd": "(e) hand C simd (-ffast-math, libmvec)", "e-omp2": "(e) hand C simd, 2 threads",
        "a-adaptive": "(a) adaptive law", "a-robust": "(a) robust law",
        "b-adaptive": "(b) vm adaptive law", "b-robust": "(b) vm robust law",
    }
    ps = res.get("per_agent_step", {}).get("by_m", {})
    order = ["e-scalar", "e-simd", "e-omp2", "a", "a-fast", "a-2thr", "b", "c",
             "a-adaptive", "a-robust", "b-adaptive", "b-robust"]
    for k in order:
        for m, blk in ps.items():
            if k not in blk["impls"]:
                continue
            d = blk["impls"][k]
            target, met = "", None
            if k == "a" and int(m) >= 100:
                target = "<= 1.3x e-scalar"
                met = d["ratio_vs_e_scalar"]["median"] <= 1.3
            add(labels[k], int(m), d["ns_per_agent_step"], "ns/agent-step",
                d["ratio_vs_e_scalar"], target, met,
                f"{d['steps_per_call']} steps/call x {d['calls_per_sample']}")
    for m, blk in ps.items():
        d = blk["impls"]["a-fast"]
        st = d["ratio_vs_e_simd"]
        add("(a) -ffast-math / (e) simd [stretch]", int(m), st, "ratio", None,
            "<= 1.5x e-simd" if int(m) >= 100 else "",
            st["median"] <= 1.5 if int(m) >= 100 else None)
    for m, blk in ps.items():
        im = blk["impls"]
        if "a-2thr" in im:
            sp = [x / y for x, y in zip(im["a"]["samples"], im["a-2thr"]["samples"])]
            add("(a) speed-up 2 threads / 1", int(m), stats(sp), "x", None,
                "> 1.3x (both cores pay)", statistics.median(sp) > 1.3)
            sp = [x / y for x, y in zip(im["e-simd"]["samples"], im["e-omp2"]["samples"])]
            add("(e) simd speed-up 2 threads / 1", int(m), stats(sp), "x")
    dg = res.get("diagnose")
    if dg:
        for k, lab in (("strict", "diag leader-only step (m = 0), strict"),
                       ("fast", "diag leader-only step (m = 0), -ffast-math")):
            add(lab, 0, dg["leader_only_ns_per_step"][k], "ns/step",
                note=f"{dg['hoisted_terms']} hoisted terms, cache {dg['cache_k1']}")
    tts = res.get("time_to_solution")
    if tts:
        ta = tts["a"]
        base = tts["e-scalar"]["samples"]

        def r(xs):          # per-round ratios against the hand C run in the same round
            return stats([x / b for x, b in zip(xs, base)])

        add(f"tts (a) engine loop, dt={ta['dt']:g}, err {ta['max_error']:.1e}", 5,
            ta["engine_s"], "s", r(ta["engine_samples"]))
        add(f"tts (a) simulate(), dt={ta['dt']:g}, err {ta['simulate_max_error']:.1e}", 5,
            ta["simulate_s"], "s", r(ta["simulate_samples"]))
        add(f"tts (e) hand C scalar, dt={ta['dt']:g}, err {tts['e-scalar']['max_error']:.1e}",
            5, tts["e-scalar"]["s"], "s", r(base))
        add(f"tts (e) hand C simd, dt={ta['dt']:g}, err {tts['e-simd']['max_error']:.1e}", 5,
            tts["e-simd"]["s"], "s", r(tts["e-simd"]["samples"]))
        for meth, d in tts["d"].items():
            if d["chosen"] is None:
                add(f"tts (d) {meth}: target not reached", 5, None, "s")
                continue
            c = d["chosen"]
            add(f"tts (d) {meth}, rtol=atol={c['rtol']:.1e}, err {c['max_error']:.1e}, "
                f"nfev {c['nfev']}", 5, d["s"], "s", r(d["samples"]))
        for what, key in (("engine loop", "a-engine"), ("simulate()", "a-simulate")):
            st = tts.get("speedup_best_d_over_a", {}).get(key)
            if st:
                add(f"tts speed-up best (d) [{tts['best_d']}] / (a) {what}", 5, st, "x",
                    None, ">= 10x", st["median"] >= 10, "per-round ratios")
    cg = res.get("codegen")
    if cg:
        hc = cg["handc_compile_s"]["median"]
        for r0 in cg["cold"]:
            x = r0["generate_cold_s"]
            add("codegen+compile cold (generate force=True)", r0["m"],
                {"median": x, "min": x, "max": x}, "s",
                {"median": x / hc, "min": x / hc, "max": x / hc}, "<= 10 s", x <= 10,
                f"derive {r0['stage_times']['derive_s']:.1f}+emit "
                f"{r0['stage_times']['emit_s']:.1f}+compile {r0['stage_times']['compile_s']:.1f}")
        add("codegen+compile cold, all m", None, cg["cold_s"], "s", None, "<= 10 s",
            cg["cold_s"]["median"] <= 10,
            "one key for all m" if cg["one_key_for_all_m"] else "KEYS DIFFER BY m")
        for m, st in cg["warm_s"].items():
            add("codegen warm (cache hit)", int(m), st, "s", None, "<= 0.5 s",
                st["max"] <= 0.5)
        add("hand C compile (cc -O3, scalar)", None, cg["handc_compile_s"], "s",
            {"median": 1.0, "min": 1.0, "max": 1.0})
    mem = res.get("memory")
    if mem:
        by = {}
        for r0 in mem["runs"]:
            by.setdefault(r0["m"], {})[r0["impl"]] = r0
        for impl, lab in (("a", "(a) chainsym"), ("c", "(c) NumPy"), ("e", "(e) hand C")):
            for m, d in sorted(by.items()):
                r0 = d[impl]
                eb = max(d["e"]["delta_mb"], 1e-3)
                st = {"median": r0["peak_mb"], "min": r0["peak_mb"], "max": r0["peak_mb"]}
                q = r0["delta_mb"] / eb
                add(f"peak RSS {lab}", m, st, "MB", {"median": q, "min": q, "max": q}, "", None,
                    f"+{r0['delta_mb']:.1f} MB over the process after imports "
                    f"({r0['baseline_mb']:.0f} MB); ratio = increments")
    big = res.get("big")
    if big:
        st = {"median": big["wall_s"], "min": big["wall_s"], "max": big["wall_s"]}
        add(f"100,000 agents x {big['steps']} steps, {big['via']}, {big['threads']} thr",
            big["m"], st,
            "s", None, "runs", big["complete"] and big["finite"] and big["steps"] >= 1000,
            f"loop {big['engine_wall_s']:.1f} s = {big['ns_per_agent_step']:.0f} ns/agent-step")
    return rows


def print_table(rows: list[dict]) -> None:
    def num(x):
        if x is None:
            return "-"
        ax = abs(x)
        if ax >= 1e4:
            return f"{x:,.0f}"
        if ax >= 100:
            return f"{x:.0f}"
        if ax >= 10:
            return f"{x:.1f}"
        if ax >= 0.1:
            return f"{x:.2f}"
        return f"{x:.3g}"
    head = ("figure", "m", "median", "min-max", "unit", "x e-scalar [min-max]", "target", "met",
            "note")
    lines = []
    for r in rows:
        ratio = "-" if not r["ratio"] else (f"{r['ratio']['median']:.2f} "
                                           f"[{r['ratio']['min']:.2f}-{r['ratio']['max']:.2f}]")
        spread = "-" if r["min"] is None else f"{num(r['min'])}-{num(r['max'])}"
        met = "" if r["met"] is None else ("yes" if r["met"] else "NO")
        lines.append((r["figure"], "" if r["m"] is None else f"{r['m']:,}", num(r["median"]),
                      spread, r["unit"], ratio, r["target"], met, r["note"]))
    w = [max(len(str(x[i])) for x in lines + [head]) for i in range(len(head))]
    fmt = " | ".join(f"{{:{'<' if i in (0, 4, 6, 8) else '>'}{w[i]}}}" for i in range(len(head)))
    print(fmt.format(*head))
    print("-+-".join("-" * x for x in w))
    for x in lines:
        print(fmt.format(*x))


# ============================================================================ main

def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="~1-minute smoke run")
    ap.add_argument("--graph", choices=("ring", "random"), default="ring",
                    help="graph for the per-agent-step figures (random: degree 4)")
    ap.add_argument("--root", default=None, help="artifact cache root (default: generated/)")
    ap.add_argument("--out", default=None,
                    help="results file (default benchmarks/results.json; --quick: "
                         "benchmarks/results-quick.json)")
    ap.add_argument("--only", default=None,
                    help="comma list of parts: correctness,per_step,diagnose,tts,codegen,"
                         "memory,big (correctness always runs)")
    ap.add_argument("--child", choices=("cold", "mem"), help=argparse.SUPPRESS)
    ap.add_argument("--m", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--impl", help=argparse.SUPPRESS)
    ap.add_argument("--delta", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child == "cold":
        print(json.dumps(child_cold(args.m, args.root)))
        return 0
    if args.child == "mem":
        if args.root:
            os.environ["CHAINSYM_GENERATED"] = args.root
        print(json.dumps(child_mem(args.impl, args.m, [float(v) for v in args.delta.split(",")])))
        return 0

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
             ("diagnose", part_diagnose), ("tts", part_tts), ("codegen", part_codegen), ("memory", part_memory),
             ("big", part_big)]
    only = set(args.only.split(",")) if args.only else None
    for name, fn in parts:
        if only and name not in only and name != "correctness":
            continue
        t0 = time.perf_counter()
        snap = load_snapshot()
        res.setdefault("load", {})[name] = snap
        log(f"--- {name} (load average {snap['loadavg1']:.2f}, "
            f"{snap.get('procs_running', '?')} runnable)")
        fn(ctx, res)
        res["parts_s"][name] = time.perf_counter() - t0
        log(f"--- {name} took {res['parts_s'][name]:.1f}s")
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
    out = Path(args.out) if args.out else HERE / ("results-quick.json" if args.quick
                                                 else "results.json")
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1, default=float))
    os.replace(tmp, out)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
