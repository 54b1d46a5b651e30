"""The benchmark's report: one table of every figure (median, min-max over the repeats, ratio
to the scalar hand C measured in the same run, target and whether it is met), printed as the
fixed-width text the README's performance table is made from, and results.json."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .timing import ratios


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
        "b-adaptive": "(b) vm adaptive law", "b-robust": "(b) vm robust law",
    }
    ps = res.get("per_agent_step", {}).get("by_m", {})
    order = ["e-scalar", "e-simd", "e-omp2", "a", "a-fast", "a-2thr", "b", "c",
             "b-adaptive", "b-robust"]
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
        add("(a) -ffast-math / (e) simd", int(m), st, "ratio", None,
            "<= 1.0x e-simd" if int(m) >= 100 else "",
            st["median"] <= 1.0 if int(m) >= 100 else None, "per-round ratios")
    for m, blk in ps.items():
        im = blk["impls"]
        if "a-2thr" in im:
            sp = ratios(im["a"]["samples"], im["a-2thr"]["samples"])
            add("(a) speed-up 2 threads / 1", int(m), sp, "x", None,
                ">= 1.8x", sp["median"] >= 1.8, "per-round ratios")
            add("(e) simd speed-up 2 threads / 1", int(m),
                ratios(im["e-simd"]["samples"], im["e-omp2"]["samples"]), "x")
    dyn_rows(res, add)
    dyn_rows(res, add, "car", CAR_LABELS)
    from .network import network_rows
    network_rows(res, add)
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
            return ratios(xs, base)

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
    from .hit import hit_rows
    hit_rows(res, add)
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
    scale_rows(res, add)
    big = res.get("big")
    if big:
        st = {"median": big["wall_s"], "min": big["wall_s"], "max": big["wall_s"]}
        add(f"100,000 agents x {big['steps']} steps, {big['via']}, {big['threads']} thr",
            big["m"], st,
            "s", None, "runs", big["complete"] and big["finite"] and big["steps"] >= 1000,
            f"loop {big['engine_wall_s']:.1f} s = {big['ns_per_agent_step']:.0f} ns/agent-step")
    sw = res.get("sweep")
    if sw:
        def one(x):
            return {"median": x, "min": x, "max": x}
        add(f"sweep: one run in a loop (t_final {sw['t_final']:g})", 5, one(sw["per_run_s"]),
            "s/run")
        add("sweep: overhead per run, 1 worker", 5, one(sw["overhead_per_run_s"]), "s/run",
            note=f"{sw['runs']} runs; start-up {sw['workers_1']['startup_s']:.1f} s apart")
        add("sweep: speed-up 2 workers / loop", 5, one(sw["speedup_2"]), "x", None,
            ">= 1.7x", sw["speedup_2"] >= 1.7,
            "rows equal to the loop" if sw["workers_2"]["same_as_loop"] else "ROWS DIFFER")
    return rows


DYN_LABELS = {"adaptive": "adaptive", "robust-bl": "robust (boundary layer)"}
CAR_LABELS = {"car": "car-like kinematic"}


def dyn_rows(res: dict, add, part: str = "dynamic", labels: dict = DYN_LABELS) -> None:
    """Part dynamic (or car): each law's ns/agent-step with the ratio to its own scalar hand
    C, and the two target ratios (strict / hand scalar, -ffast-math / hand simd); a ratio
    whose state check failed is not reported."""
    dy = res.get(part, {}).get("by_m", {})
    for tag, lab in labels.items():
        keys = [(f"e-{tag}-scalar", f"(e) hand C {lab} scalar (baseline of its rows)"),
                (f"e-{tag}-simd", f"(e) hand C {lab} simd (-ffast-math, libmvec)"),
                (f"a-{tag}", f"(a) {lab}, strict"),
                (f"a-{tag}-fast", f"(a) {lab}, -ffast-math")]
        for k, label in keys:
            for m, blk in dy.items():
                d = blk.get(tag, {}).get("impls", {}).get(k)
                if d is None:
                    continue
                chk = d.get("check")
                ok = chk is None or chk["ok"]
                note = f"{d['steps_per_call']} steps/call x {d['calls_per_sample']}"
                if chk:
                    note += f"; state vs (a) {chk['rel_err']:.0e}" + ("" if ok else
                                                                      " CHECK FAILED")
                ratio = d["ratio_vs_e_scalar"] if ok else None
                add(label, int(m), d["ns_per_agent_step"], "ns/agent-step", ratio, "", None,
                    note)
        for k, other, base, label in (
                (f"a-{tag}", f"e-{tag}-scalar", "ratio_vs_e_scalar",
                 f"(a) {lab} strict / (e) {lab} scalar"),
                (f"a-{tag}-fast", f"e-{tag}-simd", "ratio_vs_e_simd",
                 f"(a) {lab} -ffast-math / (e) {lab} simd")):
            for m, blk in dy.items():
                im = blk.get(tag, {}).get("impls", {})
                if k not in im:
                    continue
                checks = [im[x].get("check") for x in (k, other) if im[x].get("check")]
                if all(c["ok"] for c in checks):
                    add(label, int(m), im[k][base], "ratio", None, "<= 1.2x",
                        im[k][base]["median"] <= 1.2, "per-round ratios")
                else:
                    add(label, int(m), None, "ratio", None, "<= 1.2x", False,
                        "CHECK FAILED: not reported")


def scale_rows(res: dict, add) -> None:
    """Part scale: whole `chainsym simulate` runs against m."""
    sc = res.get("scale")
    if not sc:
        return

    def one(x):
        return {"median": x, "min": x, "max": x}
    base = sc["base"]
    for r in sc["runs"]:
        m = r["m"]
        add(f"scale: chainsym simulate, whole process ({sc['threads']} thr)", m,
            one(r["wall_s"]), "s", None, "", None,
            f"{r['steps']} steps; user {r['user_s']:.1f} s, sys {r['sys_s']:.1f} s")
        add("scale: set-up = whole - loop", m, one(r["setup_s"]), "s", None, "", None,
            f"{r['setup_us_per_agent']:.1f} us/agent over m={base['m']} "
            f"({base['setup_s']:.2f} s)")
        add("scale: loop (summary wall_time_s)", m, one(r["loop_s"]), "s", None, "", None,
            f"{r['loop_ns_per_agent_step']:.0f} ns/agent-step")
        q = r["peak_over_formula"]
        add("scale: peak RSS of the process", m, one(r["peak_rss_mb"]), "MB",
            {"median": q, "min": q, "max": q}, "", None,
            f"ratio = peak / formula {r['formula_mb']:.1f} MB; "
            f"{r['bytes_per_agent']:.0f} B/agent over m={base['m']} "
            f"({base['peak_rss_mb']:.0f} MB), formula {r['formula_bytes_per_agent']:.0f}")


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



def write_results(res: dict, out: Path) -> None:
    """results.json, atomically (a temporary file renamed over it)."""
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(res, indent=1, default=float))
    os.replace(tmp, out)
