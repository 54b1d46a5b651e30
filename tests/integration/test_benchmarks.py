"""The benchmark's own machinery (benchmarks/): the hand C of the dynamic laws agrees with
chainsym to rounding, part scale's memory formula is the driver's work array, and its
launcher measures a child's own peak RSS."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from benchmarks import cases, handc, scale

DELTA = [0.7215, 1.399334, 1.119188]        # any fixed bound (as the benchmark fixes it)


def _spec(m, law, phi=None):
    d = cases.team_dict(m, law=law, delta=DELTA)
    d["team"]["initial"]["box"] = [[-1, 1], [-1, 1], [-0.5, 0.5]]
    if phi:
        d["controller"]["boundary_layer"] = phi
    return cases.spec_of(d)


@pytest.mark.parametrize("law,variant,phi", [("adaptive", "ada-scalar", None),
                                             ("robust", "rob-scalar", 5e4)])
@pytest.mark.slow
def test_dynamic_hand_c_matches_chainsym(build, tmp_path, law, variant, phi):
    spec = _spec(12, law, phi)
    art = build(spec)
    cr = cases.ChainsymRun(spec, art, law, DELTA)
    S0 = cr.S.copy()
    lib = handc.build(variant, tmp_path)[0]
    h = handc.DynHandC(lib, cases.dyn_case_from_spec(spec, DELTA, law), 1e-3)
    h.match(0)                                  # initial_velocity: matched, by the hand C
    assert cases.rel_err(h.state(), S0) < 1e-13
    assert cr.run(0, 30).status == 0
    assert cr.run(30, 20).status == 0
    assert h.run(0, 30) == 0 and h.run(30, 20) == 0
    assert cases.rel_err(S0, cr.S) > 1e-2        # it moved
    assert cases.rel_err(h.state(), cr.S) < 1e-12


CAR_DELTA = [0.5, 1.505065, 0.515560, 0.244218]


@pytest.mark.slow
def test_car_hand_c_matches_chainsym(build, tmp_path):
    spec = cases.spec_of(cases.car_dict(12, delta=CAR_DELTA))
    art = build(spec)
    cr = cases.ChainsymRun(spec, art, "kinematic", CAR_DELTA)
    S0 = cr.S.copy()
    lib = handc.build("car-scalar", tmp_path)[0]
    h = handc.CarHandC(lib, cases.car_case_from_spec(spec, CAR_DELTA), 1e-3)
    assert np.array_equal(h.state(), S0)
    assert cr.run(0, 150).status == 0 and cr.run(150, 50).status == 0
    assert h.run(0, 150) == 0 and h.run(150, 50) == 0
    assert cases.rel_err(S0, cr.S) > 1e-2        # it moved
    assert cases.rel_err(h.state(), cr.S) < 1e-12
    # the hand C stops where chainsym's driver does: an agent outside model.domain
    assert h.P.ph_max == 1.2 and h.P.th_max == 1.4
    h.P.ph_max = 0.5 * float(np.max(np.abs(h.S[3])))
    assert h.run(200, 1) == 2


def test_car_rows_refuse_a_ratio_whose_check_failed():
    from benchmarks.report import CAR_LABELS, dyn_rows

    def impl(ns, ok):
        d = {"steps_per_call": 20, "calls_per_sample": 1,
             "ns_per_agent_step": {"median": ns, "min": ns, "max": ns},
             "ratio_vs_e_scalar": {"median": 1.1, "min": 1.1, "max": 1.1},
             "ratio_vs_e_simd": {"median": 1.1, "min": 1.1, "max": 1.1}}
        if ok is not None:
            d["check"] = {"rel_err": 1e-14 if ok else 1e-3, "tol": 1e-12, "ok": ok}
        return d
    for ok in (True, False):
        im = {"e-car-scalar": impl(100, ok), "e-car-simd": impl(50, ok),
              "a-car": impl(110, None), "a-car-fast": impl(55, ok)}
        rows = []
        dyn_rows({"car": {"by_m": {"100": {"car": {"impls": im}}}}},
                 lambda fig, m, st, unit, ratio=None, target="", met=None, note="":
                 rows.append((fig, st, ratio, met, note)), "car", CAR_LABELS)
        targets = [r for r in rows if r[0].endswith("scalar") and "/ (e)" in r[0]]
        assert len(targets) == 1
        if ok:
            assert targets[0][1]["median"] == 1.1 and targets[0][3] is True
        else:
            assert targets[0][1] is None and "CHECK FAILED" in targets[0][4]
            assert all(r[2] is None for r in rows if r[0].startswith("(e) hand C car"))


def test_scale_formula_work_is_the_drivers(build):
    from chainsym.pipeline import load_spec
    from chainsym.runtime.engines import make_engine
    from chainsym.runtime.graph import build_csr
    from chainsym.runtime.simulate import constants, globals_vector
    m = 50
    spec = load_spec(scale.case_text(m))
    assert spec.m == m and spec.n == 3
    art = build(spec)
    f = scale.formula(art, spec, m)
    L = art.manifest.layout("kinematic")
    g = build_csr(spec.graph, m)
    eng = make_engine(art, "kinematic", L, g, constants(spec, L), globals_vector(spec, L),
                      spec.simulation.dt)
    assert f["terms"]["work"] == eng.work.size * 8
    assert f["nnz"] == g.col.size
    assert f["terms"]["state"] == m * L.ns * 8 and f["samples"] == 2
    assert f["total"] == sum(f["terms"].values())


def test_launcher_reports_the_childs_own_peak_rss(tmp_path):
    big = np.ones(300 * 2**20 // 8)             # this process: > 300 MB resident
    big[::512] = 2.0
    r = subprocess.run([sys.executable, "-S", "-c", scale.LAUNCH,
                        json.dumps([sys.executable, "-S", "-c", "pass"]),
                        str(tmp_path / "log.txt")], capture_output=True, text=True, check=True)
    out = json.loads(r.stdout)
    assert out["exit"] == 0
    assert out["maxrss_kb"] < 100 * 1024, out
    assert big.sum() > 0
