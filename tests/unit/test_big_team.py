"""Large teams: array-backed teams and graphs, the hash rule, and the summary statistics.

A count team is arrays from the loader on (no Agent objects), generated graphs are arrays,
the canonical form of a team of at most LARGE_TEAM agents is the one chainsym always hashed
(the bundled specs' hashes are pinned here), and a larger team's summary.json holds
statistics whose figures agents.npz holds per agent.
"""

from __future__ import annotations

import copy
import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from chainsym.model.spec import Agent, _canon
from chainsym.model.team import LARGE_TEAM, CountNames, Edges, Team
from chainsym.runtime.agents import AgentTable, statistics
from chainsym.runtime.graph import build_csr
from chainsym.specfile import load_spec, load_spec_text

ROOT = Path(__file__).resolve().parents[2]

#: Spec.hash of the bundled specs, as chainsym computed it before teams became arrays
BUNDLED_HASHES = {
    "car-like": "197cbd742fbb09f60779e0fb8fc0e8705dcda50282d58174a265cb0a8ef4374d",
    "chained4": "4160138092b7c5755cdf6ac3b14f06169c1bba6e7892295cb413dce6c0523c8b",
    "paper-unicycle": "deb341e22fd2c8be4b563103846e6bfa6e9eef7c0c143d3eb59b69a46d8ec25e",
    "paper-unicycle-slip": "b859e335b30dcf65028e6bb976b0caf9e8ae7e02be02a65221ba525ca2b4734b",
    "unicycle-incline": "d2ca61cc62cfc2b543fa67172dd2af88957886987e6a7aa385306bfc86a1c4b9",
    "unicycle-tan": "650e1db047dfb5f1afa4d190fdd7665b34ed896f10d25fd6ad1f548c23760752",
}

CHAINED3 = {
    "format": "chainsym/1", "name": "ring3",
    "model": {"chained_form": {"n": 3, "uncertainty": {
        "x3": {"expr": "0.1*sin(t)*x2", "bound": "0.1*Abs(x2)"}}}},
    "team": {"count": 5, "initial": {"seed": 7, "box": [[-1, 1], [-1, 1], [-1, 1]]}},
    "graph": {"kind": "ring", "leader": {"r1": 1.0}},
    "leader": {"x0": [0.0, 0.0, 0.0],
               "velocities": {"v1": "0.3*cos(0.5*t)", "v2": "0.3*cos(t)"}},
    "controller": {"law": "kinematic", "eps": 0.3, "gamma": "auto", "delta": "auto",
                   "smoothing": {"decay": 1.0, "floor": 1.0e-4}},
    "simulation": {"t_final": 0.02, "dt": 1.0e-3, "record_every": 10},
}


def chained3(count: int, **team) -> dict:
    doc = copy.deepcopy(CHAINED3)
    doc["team"].update(count=count, **team)
    return doc


def text(doc: dict) -> str:
    return yaml.safe_dump(doc, sort_keys=False)


def listed(spec, doc: dict) -> dict:
    """The same team as an explicit agent list and edge list (initial states by repr)."""
    out = copy.deepcopy(doc)
    names = list(spec.agents.names)
    out["team"] = {"agents": [{"name": nm, "x0": [float(v) for v in row]}
                              for nm, row in zip(names, spec.agents.init.tolist())]}
    out["graph"] = {"edges": [[names[a], names[b]] for a, b, _ in spec.graph.edges],
                    "leader": doc["graph"]["leader"]}
    return out


# ------------------------------------------------------------------------------ loader


def test_count_team_loads_as_arrays_without_agent_objects(monkeypatch) -> None:
    made = []
    real_init = Agent.__init__

    def counting(self, *a, **k):
        made.append(1)
        real_init(self, *a, **k)
    monkeypatch.setattr(Agent, "__init__", counting)
    start = time.monotonic()
    spec = load_spec_text(text(chained3(100_000)))
    assert time.monotonic() - start < 20
    team = spec.agents
    assert isinstance(team, Team) and isinstance(team.names, CountNames)
    assert spec.m == 100_000 and team.init.shape == (100_000, 3)
    assert team.eps.strides[0] == 0 and team.parameters.shape == (100_000, 0)
    assert isinstance(spec.graph.edges, Edges) and len(spec.graph.edges) == 100_000
    assert spec.graph.edges.dst[-1] == 0 and spec.graph.edges.src[-1] == 99_999
    assert len(spec.hash) == 64 and not made
    assert team.names[99_999] == "r100000" and team.index("r100000") == 99_999
    assert team[5].name == "r6" and len(made) == 1            # built on demand only


def test_count_team_equals_the_listed_team() -> None:
    doc = chained3(9)
    spec = load_spec_text(text(doc))
    same = load_spec_text(text(listed(spec, doc)))
    for key in ("init", "beta0", "parameters", "eps"):
        assert np.array_equal(getattr(spec.agents, key), getattr(same.agents, key)), key
    assert list(spec.agents.names) == list(same.agents.names)
    assert spec.graph == same.graph and spec.agents == same.agents
    assert spec.hash == same.hash                    # small teams: the per-agent form
    csr_a, csr_b = build_csr(spec.graph, spec.m), build_csr(same.graph, same.m)
    assert all(np.array_equal(getattr(csr_a, k), getattr(csr_b, k))
               for k in ("rowptr", "col", "w", "b"))


@pytest.mark.parametrize("kind", ["ring", "path", "star", "complete"])
@pytest.mark.parametrize("directed", [False, True])
def test_generated_graphs_as_before(kind: str, directed: bool) -> None:
    m = 6
    doc = chained3(m)
    doc["graph"].update(kind=kind, directed=directed)
    if directed and kind == "path":
        doc["graph"]["leader"] = {"r1": 1.0}
    spec = load_spec_text(text(doc))
    expected = {
        "ring": [(i, i + 1, 1.0) for i in range(m - 1)] + [(m - 1, 0, 1.0)],
        "path": [(i, i + 1, 1.0) for i in range(m - 1)],
        "star": [(0, j, 1.0) for j in range(1, m)],
        "complete": [(i, j, 1.0) for i in range(m) for j in range(m)
                     if i != j and (directed or i < j)],
    }[kind]
    assert list(spec.graph.edges) == expected


def test_large_random_graph_draws_distinct_senders() -> None:
    m = 3000
    doc = chained3(m)
    doc["graph"] = {"kind": "random", "degree": 3, "seed": 5, "directed": True,
                    "leader": {"r1": 1.0}}
    spec = load_spec_text(text(doc))
    e = spec.graph.edges
    assert len(e) == 3 * m and np.all(e.src != e.dst)
    assert np.array_equal(np.bincount(e.dst, minlength=m), np.full(m, 3))
    pairs = e.src * m + e.dst
    assert np.unique(pairs).size == pairs.size
    again = load_spec_text(text(doc))
    assert spec.graph == again.graph and spec.hash == again.hash


def test_build_csr_matches_the_edge_loop() -> None:
    rng = np.random.default_rng(1)
    m = 40
    for directed in (False, True):
        pairs = {(int(a), int(b)) for a, b in rng.integers(0, m, (120, 2)) if a != b}
        if not directed:
            pairs = {(min(p), max(p)) for p in pairs}
        triples = [(a, b, float(w)) for (a, b), w in zip(sorted(pairs), rng.uniform(0.5, 2, 200))]
        from chainsym.model.spec import Graph
        g = Graph(directed=directed, edges=tuple(triples), leader=((3, 1.0), (3, 0.5), (7, 2.0)))
        csr = build_csr(g, m)
        A = np.zeros((m, m))
        for a, b, w in triples:
            A[b, a] += w
            if not directed:
                A[a, b] += w
        dense = np.zeros((m, m))
        for j in range(m):
            for k in range(csr.rowptr[j], csr.rowptr[j + 1]):
                dense[j, csr.col[k]] += csr.w[k]
            assert np.all(np.diff(csr.col[csr.rowptr[j]:csr.rowptr[j + 1]]) > 0)
        assert np.array_equal(dense, A)
        assert csr.b[3] == 1.5 and csr.b[7] == 2.0


def test_large_team_errors_name_the_agent() -> None:
    doc = chained3(5000)
    doc["graph"] = {"kind": "path", "directed": True, "leader": {"r2": 1.0}}
    with pytest.raises(Exception) as info:
        load_spec_text(text(doc))
    assert "1 agent(s) cannot be reached from the leader: r1" in str(info.value)
    doc["graph"] = {"kind": "ring", "leader": {"r5001": 1.0}}
    with pytest.raises(Exception, match="unknown agent 'r5001'"):
        load_spec_text(text(doc))
    doc = chained3(5000)
    doc["model"]["domain"] = {"x1": [-0.999, 1.0]}
    with pytest.raises(Exception, match="starts outside the model's domain"):
        load_spec_text(text(doc))


# -------------------------------------------------------------------------------- hash


@pytest.mark.parametrize("name", sorted(BUNDLED_HASHES))
def test_bundled_spec_hashes_are_unchanged(name: str) -> None:
    spec = load_spec(ROOT / "specs" / f"{name}.yaml")
    assert spec.hash == BUNDLED_HASHES[name]


def test_small_teams_keep_the_per_agent_canonical_form() -> None:
    for m in (3, LARGE_TEAM):
        spec = load_spec_text(text(chained3(m)))
        canon = spec.canonical()
        assert canon["agents"] == _canon(tuple(spec.agents))       # Agent by Agent
        assert canon["graph"]["edges"] == _canon(tuple(spec.graph.edges))


def test_large_count_team_hashes_its_generator() -> None:
    doc = chained3(LARGE_TEAM + 1)
    spec = load_spec_text(text(doc))
    canon = spec.canonical()
    assert canon["agents"]["generator"] == {
        "count": LARGE_TEAM + 1, "seed": 7, "box": [["-1.0", "1.0"]] * 3}
    assert canon["agents"]["eps"] == ["0.3"]
    assert canon["graph"]["edges"] == {"generator": {"kind": "ring"}}
    other = copy.deepcopy(doc)
    other["team"]["initial"]["seed"] = 8
    eps = copy.deepcopy(doc)
    eps["controller"]["eps"] = 0.31
    hashes = {spec.hash, load_spec_text(text(other)).hash, load_spec_text(text(eps)).hash}
    assert len(hashes) == 3 and load_spec_text(text(doc)).hash == spec.hash
    start = time.monotonic()
    big = load_spec_text(text(chained3(200_000)))
    assert len(big.hash) == 64 and time.monotonic() - start < 20


def test_large_listed_team_hashes_its_arrays() -> None:
    doc = chained3(LARGE_TEAM + 1)
    spec = load_spec_text(text(doc))
    explicit = listed(spec, doc)
    a = load_spec_text(text(explicit))
    assert a.agents == spec.agents and "generator" not in a.canonical()["agents"]
    assert set(a.canonical()["graph"]["edges"]) == {"src", "dst", "w"}
    explicit["team"]["agents"][17]["x0"][1] += 1e-12
    assert load_spec_text(text(explicit)).hash != a.hash


# ----------------------------------------------------------------------------- summary


def test_statistics_equal_a_brute_force_computation() -> None:
    rng = np.random.default_rng(4)
    m = 2500
    v = rng.uniform(0, 1, m)
    v[[10, 400]] = v[3]                                    # ties: agent order
    v[77] = np.nan
    names = CountNames(m)
    st = statistics(v, names, k=6)
    order = sorted(range(m), key=lambda j: (-(np.inf if np.isnan(v[j]) else v[j]), j))
    assert [nm for nm, _ in st["worst"]] == [f"r{j + 1}" for j in order[:6]]
    assert st["worst"][0][0] == "r78" and np.isnan(st["max"])
    w = v[~np.isnan(v)]
    st2 = statistics(w, names, k=3)
    assert st2["max"] == float(np.max(w)) and st2["median"] == float(np.median(w))
    assert [val for _, val in st2["worst"]] == sorted(w.tolist(), reverse=True)[:3]


def test_large_team_summary_and_agents_file(tmp_path, build) -> None:
    from chainsym.report.results import write_results
    from chainsym.runtime.simulate import simulate
    m = LARGE_TEAM + 200
    spec = load_spec_text(text(chained3(m)))
    res = simulate(spec, artifact=build(spec))
    s = res.summary
    doc = s.to_dict()
    assert "agents" not in doc and doc["agents_file"] == "agents.npz"
    assert "agent_names" not in doc and doc["graph"]["links"] == m
    write_results(tmp_path / "out", res.data, s)
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert "agents.npz" in on_disk["files"]
    z = np.load(tmp_path / "out" / "agents.npz")
    assert z["name"][0] == "r1" and z["name"][-1] == f"r{m}" and z["eps"].shape == (m, 1)
    d = res.data
    ex = np.linalg.norm(d["x"] - d["xd"][:, None, :], axis=2)
    ez = np.linalg.norm(d["z"] - d["xd"][:, None, :], axis=2)
    brute = {"final_x_error": ex[-1], "peak_x_error": ex.max(axis=0),
             "final_z_error": ez[-1], "peak_z_error": ez.max(axis=0),
             "peak_input": np.abs(d["eta"]).max(axis=(0, 2))}
    for key, want in brute.items():
        assert np.array_equal(z[key], want), key
        st = on_disk["agent_statistics"][key]
        assert st["max"] == float(want.max()) and st["median"] == float(np.median(want))
        top = np.argsort(-want, kind="stable")[:10]
        assert st["worst"] == [[f"r{j + 1}", float(want[j])] for j in top]
    assert s.agents[4].final_x_error == float(ex[-1, 4])
    assert s.max_final_x_error == float(ex[-1].max())


def test_small_team_summary_keeps_per_agent_entries(chained4_spec, build) -> None:
    from chainsym.runtime.simulate import simulate
    spec = chained4_spec.with_simulation(t_final=0.1, record_every=10)
    res = simulate(spec, artifact=build(spec))
    doc = res.summary.to_dict()
    assert [a["name"] for a in doc["agents"]] == ["c1", "c2", "c3", "c4"]
    assert res.summary.agent_arrays() is None and "agent_statistics" not in doc
    assert doc["agent_names"] == ["c1", "c2", "c3", "c4"]
    assert isinstance(res.summary.agents, AgentTable)


def test_checks_in_blocks_give_the_same_figures(paper_spec, build, monkeypatch) -> None:
    """The stiffness estimate and beta's turn rate evaluated in blocks of 2 columns equal
    the figures of one call over every agent (each column is evaluated alone)."""
    from chainsym.runtime import preflight
    from chainsym.runtime.simulate import simulate
    spec = paper_spec.with_simulation(t_final=0.2, record_every=20)
    art = build(spec)
    whole = simulate(spec, "adaptive", artifact=art)
    monkeypatch.setattr(preflight, "MAP_COLUMNS", 2)
    blocks = simulate(spec, "adaptive", artifact=art)
    assert blocks.summary.max_beta_step == whole.summary.max_beta_step > 0
    assert blocks.summary.stiffness == whole.summary.stiffness
    assert [a.text for a in blocks.advice] == [a.text for a in whole.advice]


def test_check_agents_bounds_the_subset() -> None:
    from chainsym.runtime.preflight import check_agents
    assert check_agents(100, limit=200) is None
    score = np.zeros(10_000)
    score[[5, 9_999, 4_321]] = [3.0, np.nan, 2.0]
    idx = check_agents(10_000, score, limit=100)
    assert idx.size <= 100 and np.all(np.diff(idx) > 0)
    assert {5, 9_999, 4_321} <= set(idx.tolist()) and {0, 9_999} <= set(idx.tolist())
