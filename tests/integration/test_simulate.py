"""Simulation: convergence of the three laws, agreement with the independent numpy
implementation in tests/reference/, backends, and partial results."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest
import yaml

from reference.simulate import simulate as simulate_reference
from chainsym.runtime.simulate import simulate
from conftest import CHAINED4, PAPER, ROOT
from conftest import cli as _cli, cli_env as _env

LAWS = ("kinematic", "adaptive", "robust")


def _errors(data):
    ex = np.linalg.norm(data["x"] - data["xd"][:, None, :], axis=2)
    ez = np.linalg.norm(data["z"] - data["xd"][:, None, :], axis=2)
    return ex, ez


@pytest.mark.parametrize("law", LAWS)
def test_law_converges_on_paper_spec(paper_spec, build, law):
    """Bounds asserted: at t = 20 s every ||z_j - x_d|| < 0.08 and ||x_j - x_d|| < 0.4
    (eps = 0.3: x tracks x_d up to the transverse function, 'practical' tracking); the
    initial errors are ~1.5."""
    res = simulate(paper_spec, law, artifact=build(paper_spec))
    assert res.complete, res.reason
    ex, ez = _errors(res.data)
    assert ez[0].max() > 1.0
    assert ez[-1].max() < 0.08
    assert ex[-1].max() < 0.4
    # the error stays small over the last quarter of the run, not just at its end
    late = res.data["t"] >= 15.0
    assert ez[late].max() < 0.1


def _ref_compare(spec, spec_dict, build, law, t_final, dt, backend="compiled", init=None):
    spec = spec.with_simulation(t_final=t_final, dt=dt, record_every=10)
    if init is not None:
        spec = spec.with_simulation(initial_velocity=init)
        spec_dict["simulation"]["initial_velocity"] = init
    ours = simulate(spec, law, artifact=build(spec, backend))
    ref = simulate_reference(spec_dict, law, t_final, dt, record_every=10)
    assert ours.complete
    np.testing.assert_allclose(ours.data["t"], ref["t"], rtol=0, atol=1e-12)
    keys = ["x", "xd", "z", "beta"] + (["q", "qd"] if "q" in ref else []) \
        + (["u", "tau", "a_hat"] if law != "kinematic" else [])
    worst = {}
    for k in keys:
        a, b = ours.data[k], ref[k]
        assert a.shape == b.shape, k
        scale = max(1.0, float(np.max(np.abs(b))))
        worst[k] = float(np.max(np.abs(a - b))) / scale
    return worst


# The robust law's gamma_a Y sign(Y^T v~) is discontinuous at v~ = 0, which is where
# initial_velocity: matched starts: there the two implementations' last-bit differences pick
# different signs. From rest, v~ stays away from 0 over this horizon and they agree to 1e-14.
@pytest.mark.parametrize("law, init", [("kinematic", None), ("adaptive", None),
                                       ("adaptive", "rest"), ("robust", "rest")])
def test_compiled_matches_independent_reference(paper_spec, build, law, init):
    spec_dict = yaml.safe_load(PAPER.read_text())
    worst = _ref_compare(paper_spec, spec_dict, build, law, 0.3, 1e-3, init=init)
    assert max(worst.values()) <= 1e-8, worst


def test_chained4_matches_independent_reference(chained4_spec, build):
    spec_dict = yaml.safe_load(CHAINED4.read_text())
    worst = _ref_compare(chained4_spec, spec_dict, build, "kinematic", 0.5, 1e-3)
    assert max(worst.values()) <= 1e-8, worst


def test_directed_n4_spec_converges(chained4_spec, build):
    """chained4: n = 4, directed ring, leader heard by two of four agents; bound asserted:
    every ||z_j - x_d|| < 0.15 at t = 20 s (from ~1.0)."""
    assert chained4_spec.graph.directed
    res = simulate(chained4_spec, "kinematic", artifact=build(chained4_spec))
    assert res.complete
    _, ez = _errors(res.data)
    assert ez[0].max() > 0.9
    assert ez[-1].max() < 0.15


def test_practical_tracking_error_shrinks_with_eps(paper_spec, build):
    finals = []
    for eps in (0.4, 0.2, 0.1):
        agents = tuple(replace(a, eps=(eps,)) for a in paper_spec.agents)
        spec = replace(paper_spec, agents=agents).with_simulation(t_final=14.0)
        res = simulate(spec, "kinematic", artifact=build(spec))
        assert res.complete
        ex, _ = _errors(res.data)
        finals.append(float(ex[-1].max()))
    assert finals[0] > finals[1] > finals[2], finals


@pytest.mark.parametrize("law, init", [("adaptive", "matched"), ("robust", "rest")])
def test_vm_and_compiled_backends_agree(paper_spec, build, law, init):
    spec = paper_spec.with_simulation(t_final=0.5, record_every=50, initial_velocity=init)
    a = simulate(spec, law, artifact=build(spec, "compiled"))
    b = simulate(spec, law, artifact=build(spec, "vm"))
    for k in ("x", "z", "u", "tau", "beta"):
        scale = max(1.0, float(np.max(np.abs(b.data[k]))))
        assert np.max(np.abs(a.data[k] - b.data[k])) / scale < 1e-11, k


def test_divergence_saves_partial_results(tmp_path, gen_root, paper_spec, build):
    build(paper_spec)
    out = tmp_path / "res"
    r = _cli("simulate", str(PAPER), "--dt", "0.2", "--t-final", "400", "--record-every", "1",
             "--no-plots", "--quiet", "--out", str(out), env=_env(gen_root))
    assert r.returncode == 3, r.stderr
    assert "non-finite state at t =" in r.stderr and "agent r" in r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()       # stiffness warnings, then the one-line error
    assert all(x.startswith("warning: stiffness") for x in lines[:-1]) and len(lines) <= 4
    assert lines[-1].startswith("chainsym: simulation error:")
    # the closed-loop check names the step as the cause, the engine's finding as its symptom
    assert "the step is too large for the closed loop at t = 0 s" in lines[-1]
    assert len(set(re.findall(r"--dt ([0-9.e-]+)", r.stderr))) == 1   # one proposed step
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and "non-finite" in summary["reason"]
    assert summary["t_reached"] > 0
    with np.load(out / "trajectory.npz") as data:
        assert data["t"].size >= 1 and np.all(np.isfinite(data["x"]))


@pytest.mark.slow
@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), pytest.param(signal.SIGTERM, 143, marks=pytest.mark.slow)])
def test_interruption_saves_partial_results(tmp_path, gen_root, paper_spec, build, sig, status):
    build(paper_spec)
    out = tmp_path / "res"
    # explicit delta (no leader pre-pass over the long horizon): the signal lands in the loop
    doc = yaml.safe_load(PAPER.read_text())
    doc["controller"]["delta"] = [1.0, 1.5, 1.5]
    spec_file = tmp_path / "paper.yaml"
    spec_file.write_text(yaml.safe_dump(doc))
    # an explicit delta is another model hash: build it here, so that the ten seconds below
    # are spent in the loop and not in the compiler (a loaded machine compiles for longer)
    from chainsym.specfile import load_spec
    build(load_spec(spec_file))
    proc = subprocess.Popen([sys.executable, "-m", "chainsym", "simulate", str(spec_file),
                             "--t-final", "100000", "--record-every", "500", "--no-plots",
                             "--quiet", "--out", str(out)], cwd=ROOT, env=_env(gen_root),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a suite started in the background inherits SIGINT ignored
                            # (and Python then installs no handler): restore the default
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(10.0)   # past start-up and the leader pre-pass (delta: auto), inside the loop
    assert proc.poll() is None, "the run ended before the signal: raise --t-final"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert "interrupted" in err and "Traceback" not in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False
    with np.load(out / "trajectory.npz") as data:
        assert data["t"].size >= 2
        assert data["t"][-1] == pytest.approx(summary["t_reached"])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert summary["t_reached"] < 100000
