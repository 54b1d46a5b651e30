"""Saturation, formation offsets, physical metrics and the boundary layer: chainsym's
runs against the independent NumPy model in tests/reference/, across backends and threads,
and the summary's new figures against the recorded arrays."""

from __future__ import annotations

import copy
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

from reference.simulate import simulate as simulate_reference
from chainsym.artifacts.cache import generate
from chainsym.report.results import write_results
from chainsym.runtime.simulate import simulate
from chainsym.specfile import load_spec, load_spec_text
from conftest import PAPER, ROOT

T_FINAL, DT, EVERY = 10.0, 1e-3, 50


def _small_team() -> dict:
    """Three of the paper's robots, started closer to the leader, with a larger floor: the
    dynamic laws stay well-behaved over 10 s (peak |tau| ~ 160 N m at t = 0)."""
    doc = yaml.safe_load(PAPER.read_text())
    doc["team"]["agents"] = doc["team"]["agents"][:3]
    for a in doc["team"]["agents"]:
        a["q0"] = [0.3 * v for v in a["q0"]]
    doc["graph"]["edges"] = [["r1", "r2"], ["r2", "r3"]]
    doc["graph"]["leader"] = {"r1": 1.0, "r3": 1.0}
    doc["controller"]["smoothing"]["floor"] = 1e-2
    doc["simulation"].update(t_final=T_FINAL, dt=DT, record_every=EVERY)
    return doc


def _run(doc, law, build, backend="compiled"):
    spec = load_spec_text(yaml.safe_dump(doc, sort_keys=False))
    res = simulate(spec, law, artifact=build(spec, backend))
    assert res.complete, res.reason
    return spec, res


def _ref(doc, law):
    return simulate_reference(copy.deepcopy(doc), law, T_FINAL, DT, record_every=EVERY)


def _worst(ours, ref, keys):
    out = {}
    for k in keys:
        a, b = ours[k], ref[k]
        assert a.shape == b.shape, (k, a.shape, b.shape)
        out[k] = float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))
    return out


@pytest.mark.slow
def test_input_limits_clip_the_plant_and_match_the_reference(build):
    """The done-when figure: 10 s against the reference's clipped plant (~45 s)."""
    _input_limits_case(build, T_FINAL)


@pytest.mark.slow
def test_input_limits_clip_the_plant_and_match_the_reference_short(build):
    _input_limits_case(build, 1.0)


def _input_limits_case(build, t_final):
    doc = _small_team()
    doc["simulation"]["t_final"] = t_final
    doc["model"]["input_limits"] = {"tau1": [-80, 80], "tau2": [-60, 60]}
    spec, res = _run(doc, "adaptive", build)
    d = res.data
    lo, hi = np.array([-80, -60]), np.array([80, 60])
    assert np.all(d["tau"] >= lo) and np.all(d["tau"] <= hi)
    assert np.any(d["tau_cmd"] > hi) or np.any(d["tau_cmd"] < lo)      # the law asks more
    inside = (d["tau_cmd"] >= lo) & (d["tau_cmd"] <= hi)
    assert np.array_equal(d["tau"][inside], d["tau_cmd"][inside])
    ref = simulate_reference(copy.deepcopy(doc), "adaptive", t_final, DT, record_every=EVERY)
    worst = _worst(d, ref, ["q", "z", "beta", "u", "tau", "tau_cmd", "a_hat"])
    assert max(worst.values()) <= 1e-5, worst
    # summary: the fraction of samples saturated and the peak demand, per input
    for j, a in enumerate(res.summary.agents):
        cmd = d["tau_cmd"][:, j]
        frac = ((cmd < lo) | (cmd > hi)).mean(axis=0)
        assert a.saturated_fraction == pytest.approx(dict(zip(("tau1", "tau2"), frac)))
        assert a.peak_demand["tau1"] == pytest.approx(np.abs(cmd[:, 0]).max())
    assert "saturated_fraction" in res.summary.to_dict()["agents"][0]


@pytest.mark.slow
def test_velocity_limits_clip_the_kinematic_command_and_match_the_reference(build):
    doc = _small_team()
    doc["model"]["velocity_limits"] = {"u1": [-0.5, 0.5], "u2": [-1.5, 1.5]}
    spec, res = _run(doc, "kinematic", build)
    d = res.data
    assert np.all(np.abs(d["u"][..., 0]) <= 0.5) and np.all(np.abs(d["u"][..., 1]) <= 1.5)
    assert np.abs(d["u_cmd"][..., 0]).max() > 0.5
    worst = _worst(d, _ref(doc, "kinematic"), ["q", "z", "beta", "u", "u_cmd"])
    assert max(worst.values()) <= 1e-8, worst


@pytest.mark.parametrize("law", ["kinematic", "adaptive"])
@pytest.mark.slow
def test_offsets_match_the_reference(build, law):
    doc = _small_team()
    offs = [[0.0, 0.0, 0.4], [0.0, -0.3, 0.0], [0.0, 0.0, -0.4]]
    for a, c in zip(doc["team"]["agents"], offs):
        a["offset"] = c
    doc["model"]["position"] = ["X", "Y"]
    doc["model"]["heading"] = "theta"
    spec, res = _run(doc, law, build)
    keys = ["q", "z", "beta"] + (["u", "tau", "a_hat"] if law != "kinematic" else [])
    worst = _worst(res.data, _ref(doc, law), keys)
    assert max(worst.values()) <= 1e-8, worst
    # z_j tracks x_d + c_j, and the recorded z stays z
    ez = np.linalg.norm(res.data["z"][-1] - res.data["xd"][-1] - np.array(offs), axis=1)
    assert ez.max() < 0.5
    assert res.summary.max_final_z_error == pytest.approx(ez.max())
    # the robots are apart: the offsets hold them 0.3-0.8 m from each other
    assert res.summary.min_distance > 0.05


def test_min_distance_is_the_distance_of_the_recorded_positions(build, tmp_path):
    doc = _small_team()
    doc["model"]["position"] = ["X", "Y"]
    doc["model"]["heading"] = "theta"
    doc["team"]["safety_distance"] = 10.0        # every pair is closer: a warning
    spec, res = _run(doc, "kinematic", build)
    write_results(tmp_path / "out", res.data, res.summary, None)
    summ = json.loads((tmp_path / "out" / "summary.json").read_text())
    q = np.load(tmp_path / "out" / "trajectory.npz")["q"]
    P = q[:, :, :2]
    best = (np.inf, None, None)
    for k in range(P.shape[0]):
        for i in range(3):
            for j in range(i + 1, 3):
                dist = float(np.hypot(*(P[k, i] - P[k, j])))
                if dist < best[0]:
                    best = (dist, [spec.agents[i].name, spec.agents[j].name], k)
    assert summ["min_distance"] == best[0]
    assert summ["min_distance_pair"] == best[1]
    assert summ["min_distance_t"] == pytest.approx(best[2] * DT * EVERY)
    assert any(w.startswith("safety:") for w in summ["warnings"])
    a = summ["agents"][0]
    qd = np.load(tmp_path / "out" / "trajectory.npz")["qd"]
    assert a["final_position_error"] == pytest.approx(np.hypot(*(q[-1, 0, :2] - qd[-1, :2])))
    dth = (q[:, 0, 2] - qd[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert a["peak_heading_error"] == pytest.approx(np.abs(dth).max())


def test_heading_outside_pi_starts_at_the_equivalent_angle(build):
    doc = _small_team()
    doc["model"]["heading"] = "theta"
    doc["team"]["agents"][0]["q0"][2] += 2 * np.pi
    spec, res = _run(doc, "kinematic", build)
    assert res.data["q"][0, 0, 2] == pytest.approx(doc["team"]["agents"][0]["q0"][2] - 2 * np.pi)
    assert any(w.startswith("heading:") for w in res.summary.warnings)


@pytest.mark.slow
def test_boundary_layer_robust_agrees_across_backends_and_with_the_reference(build,
                                                                              gen_root):
    # the layer must be wide for the explicit step: inside it the robust term's slope is
    # gamma_a |Y|^2 / phi, and eta' (in Y) is large early on. With phi = 0.5 RK4 chatters
    # inside the layer and the backends part by 1e-2 within 0.05 s; with 50 they agree to 1e-12
    doc = _small_team()
    doc["controller"]["boundary_layer"] = 50.0
    doc["model"]["dynamics"]["disturbance_bound"] = 0.5        # rho sat(v~/phi) too
    doc["simulation"]["initial_velocity"] = "matched"
    spec = load_spec_text(yaml.safe_dump(doc, sort_keys=False))
    runs = {"compiled": simulate(spec, "robust", artifact=build(spec)),
            "vm": simulate(spec, "robust", artifact=build(spec, "vm")),
            "fast": simulate(spec, "robust",
                             artifact=generate(spec, root=gen_root, fast_math=True))}
    for r in runs.values():
        assert r.complete
    base = runs["compiled"].data
    for name in ("vm", "fast"):
        for k in ("q", "u", "beta", "tau"):
            assert np.max(np.abs(runs[name].data[k] - base[k])) <= 1e-9, (name, k)
    short = copy.deepcopy(doc)
    short["simulation"]["t_final"] = 1.0
    ref = simulate_reference(short, "robust", 1.0, DT, record_every=EVERY,     # delta: auto
                             delta=runs["compiled"].summary.delta)             # of 10 s
    head = {k: v[:ref["t"].size] for k, v in base.items()}
    worst = _worst(head, ref, ["q", "z", "beta", "u", "tau"])
    assert max(worst.values()) <= 1e-8, worst


@pytest.mark.slow
def test_boundary_layer_robust_matches_the_reference_over_10_s(build):
    doc = _small_team()
    doc["controller"]["boundary_layer"] = 50.0
    doc["model"]["dynamics"]["disturbance_bound"] = 0.5
    spec, res = _run(doc, "robust", build)
    worst = _worst(res.data, _ref(doc, "robust"), ["q", "z", "beta", "u", "tau"])
    assert max(worst.values()) <= 1e-8, worst


@pytest.mark.slow
def test_features_one_and_two_threads_bitwise_equal(gen_root):
    """A counted team of 300 (threads are used from 256 agents) in a formation, with limits."""
    doc = yaml.safe_load(PAPER.read_text())
    doc["name"] = "formation-threads"
    doc["model"].update(position=["X", "Y"], heading="theta",
                        input_limits={"tau1": [-80, 80]},
                        velocity_limits={"u1": [-1, 1]})
    doc["team"] = {"count": 300, "initial": {"seed": 3, "box": [[-1, 1], [-1, 1], [-0.5, 0.5]]},
                   "formation": {"kind": "grid", "spacing": 0.4}}
    doc["graph"] = {"kind": "ring", "leader": {"r1": 1.0, "r100": 1.0, "r200": 1.0}}
    doc["controller"]["boundary_layer"] = 0.05
    doc["simulation"].update(t_final=0.2, record_every=20)
    spec = load_spec_text(yaml.safe_dump(doc, sort_keys=False))
    art = generate(spec, root=gen_root)
    for law in ("kinematic", "adaptive", "robust"):
        one = simulate(spec, law, artifact=art, threads=1).data
        two = simulate(spec, law, artifact=art, threads=2).data
        for k in one:
            assert np.array_equal(one[k], two[k]), (law, k)


def test_formation_offsets_are_the_body_frame_offsets():
    doc = yaml.safe_load(PAPER.read_text())
    doc["model"].update(position=["X", "Y"], heading="theta")
    doc["team"] = {"count": 4, "initial": {"seed": 1, "box": [[0, 1], [0, 1], [0, 0]]},
                   "formation": {"kind": "line", "spacing": 0.5}}
    doc["graph"] = {"kind": "path", "leader": {"r1": 1.0}}
    spec = load_spec_text(yaml.safe_dump(doc, sort_keys=False))
    # (0, a, b): the paper robot's x2, x3 are the position in the heading frame
    assert [a.offset for a in spec.agents] == [(0.0, 0.0, -0.75), (0.0, 0.0, -0.25),
                                               (0.0, 0.0, 0.25), (0.0, 0.0, 0.75)]
    doc["team"]["formation"]["kind"] = "circle"
    spec = load_spec_text(yaml.safe_dump(doc, sort_keys=False))
    c = np.array([a.offset for a in spec.agents])[:, 1:]
    assert np.linalg.norm(c[0] - c[1]) == pytest.approx(0.5)


def test_specs_without_the_fields_keep_their_hashes():
    """No new field of the canonical form appears when a spec does not use it (unicycle-tan
    declares none of them; paper-unicycle declares position and heading)."""
    paper_spec = load_spec(ROOT / "specs" / "unicycle-tan.yaml")
    canon = paper_spec.canonical()
    assert not {"input_limits", "velocity_limits", "position", "heading"} & set(canon["model"])
    assert "boundary_layer" not in canon["controller"] and "safety_distance" not in canon
    assert all("offset" not in a for a in canon["agents"])
    spec = paper_spec.with_values({"controller.boundary_layer": 0.1})
    assert spec.hash != paper_spec.hash and spec.model_hash() != paper_spec.model_hash()


@pytest.mark.slow
def test_cli_warns_when_saturated_error_grows(tmp_path):
    doc = _small_team()
    doc["model"]["input_limits"] = {"tau1": [-20, 20], "tau2": [-20, 20]}
    doc["simulation"]["t_final"] = 2.0
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    env = {"PYTHONPATH": str(ROOT), "CHAINSYM_GENERATED": str(tmp_path / "gen"),
           "PATH": "/usr/bin:/bin"}
    p = subprocess.run([sys.executable, "-m", "chainsym", "simulate", str(path), "--law",
                        "adaptive", "--out", str(tmp_path / "out"), "--no-plots", "--quiet"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "warning: saturation:" in p.stderr
