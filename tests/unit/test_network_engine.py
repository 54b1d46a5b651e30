"""The engines' side of the network block: switching pieces, the message count, the lost
fraction, the delay's ring against a hand-delayed exchange, and the vm/compiled agreement
on every ingredient (the comparisons with the independent model are in test_network.py)."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest

import chainsym
from chainsym.model.spec import Graph, Network, Switch
from chainsym.runtime.exchange import NetSetup, keys, normals, uniforms
from chainsym.runtime.graph import build_csr

CHAINED4 = "specs/chained4.yaml"


@pytest.fixture(scope="module")
def spec():
    return chainsym.load_spec(CHAINED4).with_simulation(t_final=0.4)


def _run(spec, net, **kw):
    return chainsym.simulate(dc.replace(spec, network=net), **kw)


def _close(a, b):
    return max(float(np.max(np.abs(a.data[k] - b.data[k]))) for k in a.data
               if a.data[k].dtype.kind == "f")


def test_segments_cut_at_switches():
    g = build_csr(Graph(False, ((0, 1, 1.0),), ((0, 1.0),)), 2)
    net = NetSetup((g, g, g), (0, 10, 25), False)
    assert list(net.segments(0, 40)) == [(0, 10, 0), (10, 15, 1), (25, 15, 2)]
    assert list(net.segments(12, 5)) == [(12, 5, 1)]
    assert list(net.segments(5, 5)) == [(5, 5, 0)]
    assert net.graph_at(9) == 0 and net.graph_at(10) == 1 and net.graph_at(99) == 2


def test_generator_words_are_uniform_and_normal():
    k = keys(3, 17, 2, np.arange(200_000))
    u = uniforms(k, 0)
    assert 0.0 <= u.min() and u.max() < 1.0
    assert abs(u.mean() - 0.5) < 5e-3 and abs(u.var() - 1 / 12) < 2e-3
    z = normals(k, 1)
    assert abs(z.mean()) < 1e-2 and abs(z.std() - 1.0) < 1e-2
    # another stage, step or seed gives other numbers
    assert not np.array_equal(u, uniforms(keys(3, 17, 1, np.arange(200_000)), 0))
    assert not np.array_equal(u, uniforms(keys(4, 17, 2, np.arange(200_000)), 0))


def test_lost_fraction_and_message_count(spec):
    s = _run(spec, Network(loss=0.3, seed=11)).summary
    steps = spec.simulation.steps
    # chained4: a directed 4-ring and two pinned agents: 6 messages per exchange
    assert s.messages == 4 * steps * 6
    p = s.messages_lost / s.messages
    sd = np.sqrt(0.3 * 0.7 / s.messages)
    # the first exchange (6 messages) is always delivered
    assert abs(p - 0.3) < 5 * sd + 6 / s.messages


def test_zero_loss_and_noise_reproduce_the_ideal_run_bitwise(spec):
    ideal = chainsym.simulate(spec)
    for net in (Network(loss=0.0, noise=0.0), Network(delay=0.0, loss=0.0, seed=9)):
        r = _run(spec, net)
        assert all(np.array_equal(ideal.data[k], r.data[k]) for k in ideal.data)


def test_total_loss_freezes_what_is_heard(spec):
    """loss: 1 delivers the first exchange only: every agent keeps hearing its neighbours'
    values at t = 0, the same as a delay longer than the run."""
    lost = _run(spec, Network(loss=1.0, seed=1))
    frozen = _run(spec, Network(delay=spec.simulation.t_final + spec.simulation.dt))
    assert _close(lost, frozen) < 1e-12


def test_delay_ring_matches_a_delay_one_step_longer_than_the_run_at_the_start(spec):
    """Before step D every agent hears the values at t = 0: runs with delays D and D' > D
    agree until step D and then part."""
    dt = spec.simulation.dt
    a = _run(spec, Network(delay=100 * dt))
    b = _run(spec, Network(delay=300 * dt))
    t = a.data["t"]
    early = t <= 100 * dt + 1e-12
    late = t > 101 * dt
    assert np.max(np.abs(a.data["x"][early] - b.data["x"][early])) == 0.0
    assert np.max(np.abs(a.data["x"][late] - b.data["x"][late])) > 1e-8


@pytest.mark.parametrize("net", [
    Network(noise=1e-3, seed=2),
    Network(delay=0.02, loss=0.2, seed=3),
    Network(schedule=(Switch(0.1, 100, Graph(False, ((0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)),
                                             ((1, 2.0),))),), loss=0.1, seed=4),
], ids=["noise", "delay-loss", "schedule-loss"])
def test_vm_and_compiled_agree(spec, net):
    c = _run(spec, net)
    v = _run(spec, net, backend="vm")
    assert _close(c, v) < 1e-9


def test_a_switch_changes_the_run_from_its_step_on(spec):
    dt = spec.simulation.dt
    g = Graph(False, ((0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)), ((1, 2.0),))
    ideal = chainsym.simulate(spec)
    sw = _run(spec, Network(schedule=(Switch(0.2, 200, g),)))
    t = ideal.data["t"]
    before, after = t <= 200 * dt + 1e-12, t > 201 * dt
    assert all(np.array_equal(ideal.data[k][before], sw.data[k][before])
               for k in ("x", "z", "beta"))
    assert np.max(np.abs(ideal.data["x"][after] - sw.data["x"][after])) > 1e-6


def test_a_long_schedule_builds_each_distinct_graph_once_and_finds_switches_by_bisection(
        spec, monkeypatch):
    """A schedule of 2,000 entries alternating two graphs: two CSR builds (not 2,001), the
    same graph objects shared and graph_at equal to a linear search."""
    from chainsym.runtime import network as netmod
    g_a = Graph(False, ((0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0)), ((0, 1.0),))
    g_b = Graph(False, ((0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0), (3, 0, 1.0)), ((1, 1.0),))
    dt = spec.simulation.dt
    sched = tuple(Switch(k * dt, k, g_b if k % 2 else g_a) for k in range(1, 2001))
    long_spec = dc.replace(spec, graph=g_a, network=Network(schedule=sched))
    built = []
    real = netmod.build_csr
    monkeypatch.setattr(netmod, "build_csr", lambda g, m: built.append(g) or real(g, m))
    plan = netmod.graphs_in_force(long_spec)
    assert len(plan) == 2001 and len(built) == 2
    assert len({id(g) for _, g in plan}) == 2
    net = NetSetup(tuple(g for _, g in plan), tuple(s for s, _ in plan), False)
    for k in (0, 1, 2, 999, 1000, 2000, 2001, 10 ** 6):
        linear = max(i for i, s in enumerate(net.starts) if s <= k)
        assert net.graph_at(k) == linear


@pytest.mark.parametrize("backend", ["compiled", "vm"])
def test_a_delay_longer_than_the_run_keeps_only_the_runs_history_and_the_same_numbers(
        spec, backend):
    """D > steps: every delivery is the t = 0 value, so a history of steps + 1 gives the
    same run bitwise as one of D + 1 (and as D = steps + 1)."""
    from chainsym.runtime.exchange import net_setup
    from chainsym.runtime.network import memory_bytes
    steps = round(spec.simulation.t_final / spec.simulation.dt)
    dt = spec.simulation.dt
    long = dc.replace(spec, network=Network(delay=10 ** 6 * dt))
    just = dc.replace(spec, network=Network(delay=(steps + 1) * dt))
    assert net_setup(long, build_csr(long.graph, long.m)).delay == steps + 1
    assert memory_bytes(long, "kinematic") == memory_bytes(just, "kinematic")
    a = chainsym.simulate(long, backend=backend)
    b = chainsym.simulate(just, backend=backend)
    for k in a.data:
        assert np.array_equal(a.data[k], b.data[k]), k
