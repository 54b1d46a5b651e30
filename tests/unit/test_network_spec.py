"""The network block without an engine: the loader's rules (docs/spec.md, "network"), the
planning of runtime/network.py, chainsym check's rows, the summary's network object and
the plots' switch marks (the runs themselves: test_network.py)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import yaml

from chainsym import cli
from chainsym.errors import SpecError
from chainsym.model.limits import ring_buffer_bytes
from chainsym.report.plots import make_figures, plot_context
from chainsym.runtime.summary import summarise
from chainsym.runtime import network as nw
from chainsym.runtime.preflight import Stiffness
from chainsym.specfile import load_spec_text
from conftest import CHAINED4

NET = {"delay": 0.125, "loss": 0.2, "noise": 1.0e-3, "seed": 11,
       "schedule": [{"t": 0.5, "directed": True, "edges": [["c1", "c2"]],
                     "leader": {"c1": 1.0}},
                    {"t": 1.0, "kind": "ring", "directed": True,
                     "leader": {"c1": 1.0, "c3": 2.0}}]}


def doc(network=None, t_final: float = 2.0, dt: float = 2.5e-3, **top) -> dict:
    d = yaml.safe_load(CHAINED4.read_text())
    d["simulation"].update(t_final=t_final, dt=dt, record_every=20)
    if network is not None:
        d["network"] = copy.deepcopy(network)
    d.update(top)
    return d


def load(d: dict):
    return load_spec_text(yaml.safe_dump(d, sort_keys=False))


def refused(d: dict, path: str, fragment: str) -> SpecError:
    with pytest.raises(SpecError) as info:
        load(d)
    err = info.value
    assert err.path == path, str(err)
    assert fragment in err.message, str(err)
    assert err.hint and "\n" not in str(err)
    return err


# ---- loader ---------------------------------------------------------------------------------

def test_network_block_is_read():
    spec = load(doc(NET))
    net = spec.network
    assert (net.delay, net.loss, net.noise, net.seed) == (0.125, 0.2, 1e-3, 11)
    assert net.exchanges and net.delay_steps(2.5e-3) == 50
    assert [(s.t, s.step) for s in net.schedule] == [(0.5, 200), (1.0, 400)]
    first, ring = (s.graph for s in net.schedule)
    assert first.directed and first.edges == ((0, 1, 1.0),) and first.leader == ((0, 1.0),)
    assert ring.edges == ((0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0), (3, 0, 1.0))
    assert ring.leader == ((0, 1.0), (2, 2.0))
    plain = load(doc({"schedule": [{"t": 0.5, "kind": "path", "leader": {"c1": 1}}]}))
    assert plain.network.delay is plain.network.loss is plain.network.noise is None
    assert plain.network.seed == 0 and not plain.network.exchanges
    assert not plain.network.schedule[0].graph.directed         # as in graph: default false
    assert load(doc({})).network is not None and load(doc(None)).network is None


def test_switch_steps_round_up_to_the_next_step():
    spec = load(doc({"schedule": [{"t": 0.5 + 1e-12, "kind": "ring", "leader": {"c1": 1}},
                                  {"t": 0.5011, "kind": "path", "leader": {"c1": 1}}]},
                    dt=1e-3))
    assert [s.step for s in spec.network.schedule] == [500, 502]


def test_a_spec_without_network_keeps_its_hash():
    base = load(doc())
    null = doc()
    null["network"] = None                      # null counts as absent
    assert load(null).hash == base.hash and load(null).network is None
    assert load(doc({"loss": 0.1})).hash != base.hash
    assert load(doc({"loss": 0.1})).hash != load(doc({"loss": 0.2})).hash


def test_with_values_reaches_the_network_fields():
    base = load(doc())
    lossy = base.with_values({"network.loss": 0.1})
    assert lossy.network.loss == 0.1 and lossy.network.delay is None
    assert lossy.hash == load(doc({"loss": 0.1})).hash
    more = lossy.with_values({"network.delay": 0.005, "network.noise": 0.01,
                              "network.seed": 4})
    assert (more.network.delay, more.network.noise, more.network.seed) == (0.005, 0.01, 4)
    assert more.network.delay_steps(2.5e-3) == 2
    moved = load(doc(NET)).with_values({"network.schedule.1.t": 1.5})
    assert moved.network.schedule[1].step == 600
    with pytest.raises(SpecError, match="not a whole number of steps"):
        base.with_values({"network.delay": 0.001})


@pytest.mark.parametrize("edit, path, fragment", [
    ({"delay": 0.0101}, "network.delay", "not a whole number of steps"),
    ({"delay": -0.0025}, "network.delay", "must be >= 0"),
    ({"loss": 1.01}, "network.loss", "probability in [0, 1]"),
    ({"loss": -0.1}, "network.loss", "probability in [0, 1]"),
    ({"loss": "0.1"}, "network.loss", "expected a number"),
    ({"noise": -1e-3}, "network.noise", "must be >= 0"),
    ({"noise": float("inf")}, "network.noise", "finite"),
    ({"seed": 1.5}, "network.seed", "expected an integer"),
    ({"seed": True}, "network.seed", "expected an integer"),
    ({"seed": -1}, "network.seed", "at least 0"),
    ({"seed": 2 ** 63}, "network.seed", "at most"),
    ({"sed": 1}, "network.sed", "unknown key"),
    ({"schedule": []}, "network.schedule", "at least 1"),
    ({"schedule": {"t": 1}}, "network.schedule", "expected a list"),
    ({"schedule": [3]}, "network.schedule[0]", "expected a mapping"),
    ({"schedule": [{"kind": "ring", "leader": {"c1": 1}}]}, "network.schedule[0].t",
     "missing required key 't'"),
    ({"schedule": [{"t": 1, "kind": "ring"}]}, "network.schedule[0].leader",
     "missing required key 'leader'"),
    ({"schedule": [{"t": 1, "kind": "ring", "leader": {}}]}, "network.schedule[0].leader",
     "no agent hears the leader"),
    ({"schedule": [{"t": 1, "kind": "ring", "edges": [], "leader": {"c1": 1}}]},
     "network.schedule[0].kind", "both edges and kind"),
    ({"schedule": [{"t": 1, "kind": "ring", "degree": 2, "leader": {"c1": 1}}]},
     "network.schedule[0].degree", "kind: random only"),
    ({"schedule": [{"t": 1, "edges": [["c1", "c1"]], "leader": {"c1": 1}}]},
     "network.schedule[0].edges[0]", "self loop"),
    ({"schedule": [{"t": 1, "kind": "ring", "leader": {"c7": 1}}]},
     "network.schedule[0].leader.c7", "unknown agent 'c7'"),
    ({"schedule": [{"t": 1e-13, "kind": "ring", "leader": {"c1": 1}}]},
     "network.schedule[0].t", "falls on step 0"),
    ({"schedule": [{"t": 1.999, "kind": "ring", "leader": {"c1": 1}}]},
     "network.schedule[0].t", "the end of the run"),
    ({"schedule": [{"t": 1.0, "kind": "ring", "leader": {"c1": 1}},
                   {"t": 1.0, "kind": "path", "leader": {"c1": 1}}]},
     "network.schedule[1].t", "out of order"),
])
def test_network_errors(edit, path, fragment):
    err = refused(doc(edit), path, fragment)
    if "out of order" in fragment:
        assert "sort the entries by t" in err.hint


def test_the_delay_hint_names_the_nearest_multiples():
    err = refused(doc({"delay": 0.0101}), "network.delay", "(4.04 steps)")
    assert "0.01 or 0.0125 (4 or 5 steps)" in err.hint


def test_a_delay_whose_history_does_not_fit_is_refused():
    # 4 agents, n = 4: 8 (D + 1) (16 4 + 8 4) bytes of history (form B: the kinematic law)
    err = refused(doc({"delay": 3.0e3}, t_final=4.0e3, dt=1e-4), "network.delay",
                  "needs a history of about")
    assert "GiB" in err.message
    assert ring_buffer_bytes(0, 4, 4, False) == 8 * 4 * 16 + 8 * 8 * 4


def test_reachability_with_and_without_a_schedule():
    cut = {"directed": True, "edges": [["c1", "c2"]], "leader": {"c1": 1.0}}
    # without a schedule the graph alone must reach every agent, network block or not
    refused(doc({"loss": 0.1}, graph=cut), "graph", "2 agent(s) cannot be reached")
    # with one, each graph may leave agents out ...
    later = {"t": 1.0, "directed": True, "edges": [["c2", "c3"], ["c3", "c4"]],
             "leader": {"c2": 1.0}}
    spec = load(doc({"schedule": [later]}, graph=cut))
    assert len(spec.network.schedule) == 1
    # ... but all of them together must reach every agent
    short = dict(later, edges=[["c2", "c3"]])
    err = refused(doc({"schedule": [short]}, graph=cut), "network.schedule",
                  "1 agent(s) cannot be reached from the leader in graph and the "
                  "network.schedule graphs together: c4")
    assert "schedule entry" in err.hint


# ---- runtime/network.py ---------------------------------------------------------------------

def cut_spec():
    cut = {"directed": True, "edges": [["c1", "c2"], ["c2", "c3"]], "leader": {"c1": 1.0}}
    net = {"schedule": [{"t": 0.5, "directed": True, "edges": [["c1", "c2"]],
                         "leader": {"c1": 1.0}},
                        {"t": 1.0, "kind": "ring", "leader": {"c2": 1.0}}]}
    return load(doc(net, graph=cut))


def test_graphs_in_force_and_unreachable_intervals():
    spec = cut_spec()
    plan = nw.graphs_in_force(spec)
    assert [k for k, _ in plan] == [0, 200, 400]
    assert [g.n_edges for _, g in plan] == [2, 1, 8]
    assert nw.switch_times(spec) == [0.5, 1.0]
    assert nw.unreachable_intervals(spec) == [(0.0, 0.5, ["c4"]), (0.5, 1.0, ["c3", "c4"])]
    assert nw.network_warnings(spec) == [
        "network: from t = 0 s to t = 0.5 s the graph in force leaves 1 agent(s) "
        "unreachable from the leader: c4",
        "network: from t = 0.5 s to t = 1 s the graph in force leaves 2 agent(s) "
        "unreachable from the leader: c3, c4"]
    assert nw.joint_unreachable(spec) == []
    base = load(doc())
    assert [k for k, _ in nw.graphs_in_force(base)] == [0] and nw.switch_times(base) == []
    assert nw.unreachable_intervals(base) == [] and nw.network_warnings(base) == []
    last = load(doc({"schedule": [{"t": 1.5, "edges": [["c1", "c2"]], "leader": {"c1": 1}}]}))
    assert nw.unreachable_intervals(last) == [(1.5, 2.0, ["c3", "c4"])]


def test_settings_memory_and_message_count():
    spec = load(doc(NET))
    s = nw.settings(spec)
    assert s == {"delay": 0.125, "delay_steps": 50, "loss": 0.2, "noise": 1e-3, "seed": 11,
                 "exchange": "network",
                 "schedule": [{"t": 0.5, "step": 200, "directed": True, "edges": 1,
                               "links": 1, "leader": [["c1", 1.0]]},
                              {"t": 1.0, "step": 400, "directed": True, "edges": 4,
                               "links": 4, "leader": [["c1", 1.0], ["c3", 2.0]]}]}
    assert json.loads(json.dumps(s)) == s
    assert nw.settings(load(doc())) is None
    # 8 (D + 1) 4 n m, twice for the dynamic laws, plus the leader's 8 (D + 1) 8 n
    assert nw.memory_bytes(spec, "kinematic") == 8 * 51 * 4 * 4 * 4 + 8 * 51 * 8 * 4
    assert nw.memory_bytes(spec, "adaptive") == 2 * 8 * 51 * 4 * 4 * 4 + 8 * 51 * 8 * 4
    assert nw.memory_bytes(load(doc({"schedule": NET["schedule"]})), "kinematic") == 0
    assert nw.memory_bytes(load(doc()), "kinematic") == 0
    # loss without a delay keeps no history
    assert nw.memory_bytes(load(doc({"loss": 0.2})), "kinematic") == 0
    # chained4's graph: 4 links + 2 hear the leader; then 1 + 1; then 4 + 2; 800 steps
    assert nw.message_count(spec, 800) == 4 * (200 * 6 + 200 * 2 + 400 * 6)
    assert nw.message_count(spec, 300) == 4 * (200 * 6 + 100 * 2)
    assert nw.message_count(spec, 0) == 0


# ---- summary and plots ----------------------------------------------------------------------

def _synthetic(spec, N: int = 41):
    t = np.arange(N) * 20 * spec.simulation.dt
    rng = np.random.default_rng(1)
    xd = np.stack([np.sin(t), np.cos(t), 0.1 * t, np.zeros(N)], axis=1)
    x = xd[:, None, :] + np.exp(-t)[:, None, None] * rng.normal(size=(1, spec.m, 4))
    z = x + 0.01
    return {"t": t, "x": x, "z": z, "xd": xd, "beta": np.zeros((N, spec.m, 2)),
            "eta": rng.normal(size=(N, spec.m, 2))}


def _summarise(spec, data, **counts):
    stiff = Stiffness(rate=1.0, dt_rate=1e-3, suggested_dt=1.0, suggested_floor=None, ok=True)
    return summarise(spec, "kinematic", data, spec.simulation.steps, 0.1, True, None,
                     "compiled", "art", np.zeros(4), stiff, [], 1, [], **counts)


def test_summary_network_object():
    spec = load(doc(NET))
    data = _synthetic(spec)
    s = _summarise(spec, data, messages_lost=30, messages=120)
    assert s.lost_fraction == 0.25
    d = json.loads(json.dumps(s.to_dict()))
    net = d["network"]
    assert net["lost_fraction"] == 0.25 and (net["messages"], net["messages_lost"]) == (120, 30)
    assert {k: net[k] for k in nw.settings(spec)} == nw.settings(spec)
    late = data["t"] >= 1.0 - 1e-12
    ez = np.linalg.norm(data["z"] - data["xd"][:, None, :], axis=2)[late]
    ex = np.linalg.norm(data["x"] - data["xd"][:, None, :], axis=2)[late]
    after = net["after_last_switch"]
    assert after["t"] == 1.0 and after["samples"] == 21
    assert after["final_z_error"] == pytest.approx(ez[-1].max())
    assert after["peak_x_error"] == pytest.approx(ex.max())
    assert after["mean_x_error"] == pytest.approx(ex.mean(axis=0).max())
    uncounted = _summarise(spec, data).to_dict()["network"]
    assert uncounted["lost_fraction"] is None and uncounted["messages"] is None
    # stopped before the last switch: no samples after it
    early = {k: v[:10] for k, v in data.items()}
    assert _summarise(spec, early).to_dict()["network"]["after_last_switch"] == {
        "t": 1.0, "samples": 0, "final_z_error": None, "peak_z_error": None,
        "mean_z_error": None, "final_x_error": None, "peak_x_error": None,
        "mean_x_error": None}
    lossy = load(doc({"loss": 0.1}))
    assert "after_last_switch" not in _summarise(lossy, _synthetic(lossy)).to_dict()["network"]
    # the stretches whose graph leaves agents out are warnings of the run
    assert s.warnings == tuple(nw.network_warnings(spec)) and len(s.warnings) == 1
    assert "from t = 0.5 s to t = 1 s" in s.warnings[0]


def test_summary_without_network_is_unchanged():
    spec = load(doc())
    d = _summarise(spec, _synthetic(spec), messages_lost=None, messages=None).to_dict()
    assert "network" not in d
    assert d == _summarise(spec, _synthetic(spec)).to_dict()


def _switch_times(ax) -> list[float]:
    """The x of every graph-switch mark (one LineCollection of vertical segments)."""
    from matplotlib.collections import LineCollection
    return sorted(float(seg[0][0]) for c in ax.collections if isinstance(c, LineCollection)
                  and str(c.get_label()).startswith("graph switch") for seg in c.get_segments())


def test_time_plots_mark_the_switches():
    spec = load(doc(NET))
    ctx = plot_context(spec, "kinematic")
    assert ctx.switch_times == (0.5, 1.0)
    names = [a.name for a in spec.agents]
    figs = make_figures(_synthetic(spec), (), names, "kinematic", "B", ctx)
    for name in ("chained_x1.png", "errors.png", "inputs.png"):
        for ax in figs[name].axes:
            assert _switch_times(ax) == [0.5, 1.0], name
    assert not _switch_times(figs["paths.png"].axes[0])
    plain = load(doc())
    assert plot_context(plain, "kinematic").switch_times == ()
    figs = make_figures(_synthetic(plain), (), names, "kinematic", "B",
                        plot_context(plain, "kinematic"))
    assert not any(_switch_times(ax) for f in figs.values() for ax in f.axes)


# ---- chainsym check -------------------------------------------------------------------------

def test_check_rows_with_a_schedule(tmp_path, capsys):
    path = tmp_path / "net.yaml"
    d = doc({**NET, "schedule": [NET["schedule"][0]]},
            graph={"directed": True, "edges": [["c1", "c2"], ["c2", "c3"], ["c3", "c4"]],
                   "leader": {"c1": 1.0}})
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    assert cli.main(["check", str(path)]) == 0
    out, err = capsys.readouterr()
    assert "graph from t = 0: every agent reachable from the leader" in out
    row = next(ln for ln in out.splitlines() if ln.startswith("graph from t = 0.5 s"))
    assert " warn " in row and "2 of 4 agents reached" in row and "not reached: c3, c4" in row
    row = next(ln for ln in out.splitlines() if ln.startswith("graphs together"))
    assert " pass " in row and "4 of 4 agents reached over 2 graphs" in row
    row = next(ln for ln in out.splitlines() if ln.startswith("network:"))
    assert "delay 50 steps (0.125 s)" in row and "loss 0.2" in row and "seed 11" in row
    assert "history 38.2 KiB (kinematic law)" in row
    assert "all checks pass" in out
    assert err.splitlines() == ["warning: network: from t = 0.5 s to t = 2 s the graph in "
                                "force leaves 2 agent(s) unreachable from the leader: c3, c4"]


def test_reachability_of_a_schedule_counts_a_link_repeated_in_many_graphs():
    """The union over the graphs repeats links: 256 copies of the only link to r2 still
    reach it, and r3, linked by none, is left out."""
    from chainsym.model.spec import Graph
    from chainsym.specfile.schema_graph import unreached
    g = Graph(directed=True, edges=((0, 1, 1.0),), leader=((0, 1.0),))
    assert unreached(2, [g] * 256) == []
    assert unreached(3, [g] * 256) == [2]
