"""Part 4 of the benchmark: time to solution. The paper scenario (5 robots) to t = 20 s; the
error is the max state error at t = 0, 0.02, ..., 20 against a fine RK4 reference; chainsym
takes the largest dt and solve_ivp the loosest rtol that reach the target, and all are then
timed in interleaved rounds, the hand C at chainsym's dt."""

from __future__ import annotations

import time

import numpy as np

from . import cases, handc, npkin
from .context import Ctx
from .timing import BUDGET_S, elapsed, log, median, ratios, stats


def part_tts(ctx: Ctx, res: dict) -> None:
    """Paper scenario (5 robots) to t = 20 s: max state error at t = 0, 0.02, ..., 20 against
    a fine RK4 reference; (a) picks the largest dt and (d) the loosest rtol that reach the
    target; both are then timed (repeats)."""
    from scipy.integrate import solve_ivp
    from chainsym.pipeline import simulate
    a = ctx.args
    target = 1e-4 if a.quick else 1e-6
    repeats = 1 if a.quick else 5
    T, rec_dt = 20.0, 0.02
    nsamp = int(round(T / rec_dt))
    tk = np.linspace(0.0, T, nsamp + 1)

    def spec_dt(dt):
        return cases.make_spec(None, delta=ctx.delta, dt=dt,
                                record_every=int(round(rec_dt / dt)))

    def engine_traj(dt, threads=1):
        """The recorded loop of chainsym.runtime.simulate without its extras: one engine
        call per recorded sample. None when the run stops (non-finite state)."""
        sp = spec_dt(dt)
        cr = cases.ChainsymRun(sp, ctx.art, "kinematic", ctx.delta, threads=threads)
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
        case = cases.case_from_spec(spec_dt(dt), ctx.delta)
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
    nk = npkin.NumpyKinematic(cases.case_from_spec(sp, ctx.delta))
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
    best = min(dm, key=lambda k: median(times[k])) if dm else None
    speedup = {}
    if best:
        for k in ("a-engine", "a-simulate"):
            speedup[k] = ratios(times[best], times[k])
    log(f"tts (a): dt={chosen_dt:g} (error {ladder_a[-1]['max_error']:.2g}): engine "
        f"{median(times['a-engine']):.3f}s, simulate() "
        f"{median(times['a-simulate']):.3f}s; hand C scalar "
        f"{median(times['e-scalar']):.3f}s (error {errs['e-scalar']:.2g})"
        + (f"; best (d) {best} {median(times[best]):.3f}s: speed-up "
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

