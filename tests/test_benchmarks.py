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
