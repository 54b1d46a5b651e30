"""Networks that misbehave (docs/math.md, section 13): chainsym's runs with a network block
against the independent reference (tests/reference/network.py), and the properties the
rules promise: the same run for any thread count and in both backends, a run that depends on
the seed alone, loss 0 and noise 0 that reproduce the ideal run bitwise, and the summary's
network figures.

The spec and its reference: chained4 (form B, n = 4, four agents) at dt = 2.5 ms, where the
two implementations agree to ~1e-12 over 10 s without a network; the paper's unicycle for
form A and the adaptive law over a short horizon.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import yaml

import chainsym
from chainsym.runtime import network as planned
from conftest import CHAINED4, PAPER
from reference.simulate import simulate as simulate_reference

DT = 2.5e-3
KEYS = ("x", "z", "beta", "xd", "eta")     # eta: the law at t_k with what stage 0 hears
LOSSY = {"loss": 0.3, "noise": 1.0e-3, "seed": 5}


def schedule(t1: float = 3.0, t2: float = 6.0) -> list[dict]:
    """c4 hears nobody from t = 0 (FIRST_GRAPH) until t1; from t2 an undirected ring."""
    return [{"t": t1, "directed": True, "edges": [["c1", "c2"], ["c2", "c3"], ["c3", "c4"]],
             "leader": {"c1": 1.0}},
            {"t": t2, "kind": "ring", "leader": {"c2": 1.0}}]


FIRST_GRAPH = {"directed": True, "edges": [["c1", "c2"], ["c2", "c3"]],
               "leader": {"c1": 1.0, "c3": 0.5}}


def chained4(network: dict | None, t_final: float = 2.0, dt: float = DT,
             record_every: int = 20, graph: dict | None = None) -> dict:
    doc = yaml.safe_load(CHAINED4.read_text())
    doc["simulation"].update(t_final=t_final, dt=dt, record_every=record_every)
    if graph is not None:
        doc["graph"] = graph
    if network is not None:
        doc["network"] = network
    return doc


def load(doc: dict):
    return chainsym.load_spec(yaml.safe_dump(doc, sort_keys=False))


def run(build, doc: dict, law: str = "kinematic", backend: str = "compiled", threads: int = 1):
    spec = load(doc)
    res = chainsym.simulate(spec, law, backend=backend, threads=threads,
                            artifact=build(spec, backend))
    assert res.complete, res.reason
    return spec, res


def worst(ours: dict, ref: dict, keys=KEYS) -> dict:
    """max |ours - ref| per array, relative to max(1, max |ref|)."""
    out = {}
    for k in keys:
        a, b = np.asarray(ours[k]), np.asarray(ref[k])
        assert a.shape == b.shape, (k, a.shape, b.shape)
        out[k] = float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))
    return out


def against_reference(build, doc: dict, law: str = "kinematic", keys=KEYS):
    spec, res = run(build, doc, law)
    sim = doc["simulation"]
    ref = simulate_reference(copy.deepcopy(doc), law, sim["t_final"], sim["dt"],
                             record_every=sim["record_every"])
    np.testing.assert_allclose(res.data["t"], ref["t"], rtol=0, atol=1e-12)
    return spec, res, ref, worst(res.data, ref, keys)


def bitwise(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        assert np.array_equal(a[k], b[k]), k


# ---- (a)-(c): against the reference -----------------------------------------------------

@pytest.mark.parametrize("t_final, t1, t2", [
    (3.0, 1.0, 2.0), pytest.param(10.0, 3.0, 6.0, marks=pytest.mark.slow)])
def test_switching_schedule_matches_reference(build, t_final, t1, t2):
    """A graph leaving c4 unreachable, then two scheduled graphs, over 10 s (slow; 3 s in
    the fast suite); the ideal exchange (no delay, loss or noise)."""
    doc = chained4({"schedule": schedule(t1, t2)}, t_final=t_final, graph=FIRST_GRAPH)
    spec, res, ref, err = against_reference(build, doc)
    # the trajectory to 1e-9; the law eta = chi^-1 (...) amplifies rounding while c4 hears
    # nobody (e_4 = 0, where Delta is steepest: docs/math.md section 12), to ~1e-9 relative
    assert max(err[k] for k in ("x", "z", "beta", "xd")) <= 1e-9, err
    assert err["eta"] <= 1e-8, err
    assert [k for k, _ in planned.graphs_in_force(spec)] == [0, round(t1 / DT),
                                                              round(t2 / DT)]


@pytest.mark.slow
def test_delay_of_50_steps_matches_reference(build):
    doc = chained4({"delay": 50 * DT})
    spec, res, ref, err = against_reference(build, doc)
    assert spec.network.delay_steps(DT) == 50
    assert max(err.values()) <= 1e-9, err
    ideal = simulate_reference(chained4(None), "kinematic", 2.0, DT, record_every=20)
    assert np.abs(ideal["x"] - ref["x"]).max() > 1e-3          # the delay matters


def test_loss_and_noise_match_reference(build):
    doc = chained4(dict(LOSSY))
    spec, res, ref, err = against_reference(build, doc)
    assert max(err.values()) <= 1e-9, err
    # the draws depend on (seed, k, s, p) alone: the same messages are lost
    assert res.summary.messages == int(ref["messages"])
    assert res.summary.messages_lost == int(ref["messages_lost"])


@pytest.mark.slow
def test_everything_at_once_matches_reference(build):
    """Delay, loss, noise and a switch together, over 4 s."""
    doc = chained4({**LOSSY, "delay": 8 * DT, "schedule": schedule()[:1]}, t_final=4.0,
                   graph=FIRST_GRAPH)
    _, res, ref, err = against_reference(build, doc)
    assert max(err.values()) <= 1e-9, err
    assert res.summary.messages_lost == int(ref["messages_lost"])


def test_form_a_and_the_adaptive_law_match_reference(build):
    """The paper's unicycle (form A): the kinematic law and the adaptive law, whose second
    exchange of z' shares the first one's messages (noise components n..2n-1), from rest."""
    doc = yaml.safe_load(PAPER.read_text())
    doc["simulation"].update(t_final=0.3, dt=1e-3, record_every=10, initial_velocity="rest")
    doc["network"] = {**LOSSY, "delay": 0.01}
    for law, keys in (("kinematic", ("x", "z", "beta", "q", "qd", "eta")),
                      ("adaptive", ("x", "z", "beta", "q", "u", "tau", "a_hat"))):
        _, _, _, err = against_reference(build, doc, law, keys)
        assert max(err.values()) <= 1e-8, (law, err)


# ---- (d)-(g): properties of the rules ---------------------------------------------------

def test_compiled_and_vm_agree_with_loss_and_noise(build):
    doc = chained4({**LOSSY, "delay": 4 * DT}, t_final=0.5)
    _, a = run(build, doc, backend="compiled")
    _, b = run(build, doc, backend="vm")
    err = worst(a.data, b.data, ("x", "z", "beta", "eta"))
    assert max(err.values()) <= 1e-9, err
    assert a.summary.messages_lost == b.summary.messages_lost > 0


def _large_team() -> dict:
    """300 counted agents (the driver uses threads from 256 agents on), short run."""
    doc = chained4({**LOSSY, "delay": 2 * DT,
                    "schedule": [{"t": 0.05, "kind": "path",
                                  "leader": {"r1": 1.0, "r150": 1.0}}]},
                   t_final=0.1, record_every=4,
                   graph={"kind": "ring", "leader": {"r1": 1.0, "r100": 1.0, "r200": 1.0}})
    doc["team"] = {"count": 300, "initial": {"seed": 4, "box": [[-0.5, 0.5]] * 4}}
    return doc


def test_one_and_two_threads_agree_bitwise(build):
    doc = _large_team()
    spec, one = run(build, doc, threads=1)
    _, two = run(build, doc, threads=2)
    assert spec.m == 300 and two.summary.threads == 2
    bitwise(one.data, two.data)
    assert one.summary.messages_lost == two.summary.messages_lost > 0


def test_the_seed_alone_decides(build):
    _, a = run(build, chained4(dict(LOSSY), t_final=0.5))
    _, b = run(build, chained4(dict(LOSSY), t_final=0.5))
    bitwise(a.data, b.data)
    _, c = run(build, chained4({**LOSSY, "seed": 6}, t_final=0.5))
    assert np.abs(a.data["x"] - c.data["x"]).max() > 1e-9


@pytest.mark.parametrize("network", [{"loss": 0, "noise": 0},
                                     {"delay": 0.0, "loss": 0.0, "noise": 0.0, "seed": 9}])
def test_zero_loss_and_noise_reproduce_the_ideal_run_bitwise(build, network):
    spec, net = run(build, chained4(network, t_final=1.0))
    assert spec.network.exchanges
    _, ideal = run(build, chained4(None, t_final=1.0))
    bitwise(net.data, ideal.data)
    assert net.summary.messages_lost == 0
    assert net.summary.messages == planned.message_count(spec, spec.simulation.steps)


# ---- (h): the summary ---------------------------------------------------------------------

def test_summary_reports_lost_fraction_and_the_last_switch(build, tmp_path):
    doc = chained4({**LOSSY, "schedule": schedule()[:1]}, t_final=4.0, graph=FIRST_GRAPH)
    spec, res = run(build, doc)
    s = res.summary
    assert s.messages == planned.message_count(spec, spec.simulation.steps)
    assert abs(s.lost_fraction - 0.3) < 0.02
    d = json.loads(json.dumps(s.to_dict()))
    net = d["network"]
    assert net["lost_fraction"] == pytest.approx(s.messages_lost / s.messages)
    assert net["loss"] == 0.3 and net["noise"] == 1e-3 and net["seed"] == 5
    assert net["delay"] is None and net["delay_steps"] == 0
    assert net["schedule"][0]["step"] == 1200
    after = net["after_last_switch"]
    late = res.data["t"] >= 3.0 - 1e-12
    ez = np.linalg.norm(res.data["z"] - res.data["xd"][:, None, :], axis=2)[late]
    assert after["t"] == pytest.approx(3.0) and after["samples"] == int(late.sum())
    assert after["final_z_error"] == pytest.approx(float(ez[-1].max()))
    assert after["peak_z_error"] == pytest.approx(float(ez.max()))
    assert after["mean_z_error"] == pytest.approx(float(ez.mean(axis=0).max()))
    folder = res.save(tmp_path / "res", plots=False)
    saved = json.loads((folder / "summary.json").read_text())
    assert saved["network"] == net
