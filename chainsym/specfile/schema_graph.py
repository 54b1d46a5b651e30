"""The communication graph of a spec: ``graph`` and the graphs of ``network.schedule``
(listed or generated edges, as arrays, and the agents that hear the leader).

Undirected graphs store every edge once as ``(from, to, w)`` with ``Graph.directed`` False,
meaning ``a_{to,from} = a_{from,to} = w``; leader pins are sorted by agent index.
Reachability from the leader is checked over one graph (``graph`` without a schedule) or
over the union of the graphs in force (with a schedule, ``schema_network``), by a
breadth-first search over the sparse graph.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from ..model.spec import Graph
from ..model.team import LARGE_TEAM, Edges, Team, leader_reach
from .schema_base import Reader, describe, did_you_mean
from .yamlsafe import child_path, index_path

GRAPH_KINDS = ("ring", "path", "complete", "star", "random")
MAX_EDGES = 10_000_000


def unreached(m: int, graphs: Sequence[Graph]) -> list[int]:
    """The agents (indices, in order) that the leader reaches in none of ``graphs`` taken
    together: a breadth-first search from the agents that hear the leader in any of them,
    along from -> to edges of any of them (both ways for an undirected graph), the leader
    as an extra node m (model.team.leader_reach)."""
    pins, src, dst = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for g in graphs:
        e = g.edges if isinstance(g.edges, Edges) else Edges.from_triples(g.edges)
        pins.append(np.array([j for j, _ in g.leader], dtype=np.int64))
        src += [e.src] + ([] if g.directed else [e.dst])
        dst += [e.dst] + ([] if g.directed else [e.src])
    reached = leader_reach(m, np.concatenate(pins), np.concatenate(src), np.concatenate(dst))
    return [int(j) for j in np.flatnonzero(~reached)]


def shown_names(names: Sequence[str], limit: int = 10) -> str:
    """``names`` joined by commas, the first ``limit`` only (then ", ...")."""
    return ", ".join(names[:limit]) + (", ..." if len(names) > limit else "")


class GraphReader(Reader):
    """graph, and the graphs of network.schedule."""

    def agent_ref(self, value: Any, path: str, team: Team) -> int:
        if not isinstance(value, str):
            raise self.error(path, f"expected an agent name, got {describe(value)}",
                             "write the agent's name (quote names that look like numbers)")
        try:
            return team.index(value)
        except ValueError:
            raise self.error(path, f"unknown agent {value!r}",
                             did_you_mean(value, team.names[:LARGE_TEAM], "agents")) from None

    def graph(self, value: Any, path: str, agents: Team, reachable: bool = True,
              extra: Sequence[str] = (), hints: Mapping[str, str] | None = None) -> Graph:
        """One graph. ``reachable``: every agent must be reachable from the leader in it (a
        graph without a schedule); ``extra``: further keys the mapping may hold (a schedule
        entry's t), read by the caller; ``hints``: the fix for some unknown keys."""
        data = self.names_mapping(value, path, "graph fields")
        if "edges" in data and "kind" in data:
            raise self.error(child_path(path, "kind"), "graph gives both edges and kind",
                             "use either edges or kind")
        generated = "kind" in data
        optional = (["directed"] + (["kind", "degree", "seed"] if generated else ["edges"])
                    + list(extra))
        data = self.mapping(data, path, required=["leader"] + (["kind"] if generated else []),
                            optional=optional,
                            hints={**{k: f"{k} goes with kind: random"
                                      for k in ("degree", "seed") if not generated},
                                   **(hints or {})})
        if "edges" not in data and not generated:
            raise self.error(child_path(path, "edges"), "missing required key 'edges'",
                             "give edges: [[from, to], ...] or kind: ring|path|complete|"
                             "star|random")
        directed = (False if data.get("directed") is None else
                    self.boolean(data["directed"], child_path(path, "directed")))
        m = len(agents)
        kind: str | None = None
        if generated:
            kind = self.choice(data["kind"], child_path(path, "kind"), GRAPH_KINDS)
            for key in ("degree", "seed"):
                if kind != "random" and data.get(key) is not None:
                    raise self.error(child_path(path, key),
                                     f"{key} applies to kind: random only",
                                     f"remove {key} or use kind: random")
            edges = self.generated_edges(kind, m, directed, data, path)
        else:
            edges = Edges.from_triples(self.edge_list(data["edges"], child_path(path, "edges"),
                                                      agents, directed))
        lpath = child_path(path, "leader")
        pins_raw = self.names_mapping(data["leader"], lpath, "agent names to weights")
        if not pins_raw:
            raise self.error(lpath, "no agent hears the leader",
                             "give at least one agent and its weight, e.g. {r1: 1.0}")
        pins = sorted((self.agent_ref(name, child_path(lpath, name), agents),
                       self.number(w, child_path(lpath, name), positive=True))
                      for name, w in pins_raw.items())
        graph = Graph(directed=directed, edges=edges, leader=tuple(pins))
        if reachable and not _connected(kind, directed, m):
            self.check_reachable(path, agents, [graph])
        return graph

    def edge_list(self, value: Any, path: str, index: Team,
                  directed: bool) -> list[tuple[int, int, float]]:
        items = self.seq(value, path, max_len=MAX_EDGES, what="edges")
        edges: list[tuple[int, int, float]] = []
        seen: dict[tuple[int, int], str] = {}
        for k, item in enumerate(items):
            epath = index_path(path, k)
            if not isinstance(item, list) or len(item) not in (2, 3):
                raise self.error(epath, f"expected an edge [from, to] or [from, to, weight], "
                                 f"got {describe(item)}", "write [r1, r2] or [r1, r2, 0.5]")
            a = self.agent_ref(item[0], index_path(epath, 0), index)
            b = self.agent_ref(item[1], index_path(epath, 1), index)
            w = (1.0 if len(item) == 2 else
                 self.number(item[2], index_path(epath, 2), positive=True))
            if a == b:
                raise self.error(epath, f"self loop on agent {item[0]!r}",
                                 "remove the edge; agents do not listen to themselves")
            key = (a, b) if directed else (min(a, b), max(a, b))
            if key in seen:
                raise self.error(epath, f"duplicate edge {item[0]} -> {item[1]} (also at "
                                 f"{seen[key]})", "give every edge once" +
                                 ("" if directed else "; undirected edges work both ways"))
            seen[key] = epath
            edges.append((a, b, w))
        return edges

    def generated_edges(self, kind: str, m: int, directed: bool, data: Mapping[str, Any],
                        path: str) -> Edges:
        """Edges of a ring, path, star, complete or random graph over agents in order, as
        arrays."""
        kpath = child_path(path, "kind")
        gen: dict[str, Any] = {"kind": kind}
        if kind == "complete":
            size = m * (m - 1) // (1 if directed else 2)
            if size > MAX_EDGES:
                raise self.error(kpath, f"a complete graph on {m} agents has {size} edges "
                                 f"(more than {MAX_EDGES})", "use kind: random or ring")
            if directed:            # every (i, j), i != j, in row order
                src = np.repeat(np.arange(m), m - 1)
                off = np.tile(np.arange(m - 1), m)
                dst = off + (off >= src)
            else:
                src, dst = np.triu_indices(m, 1)
            return Edges.of(src, dst, 1.0, gen)
        i = np.arange(m, dtype=np.int64)
        if kind == "path":
            return Edges.of(i[:-1], i[1:], 1.0, gen)
        if kind == "ring":
            if m >= 3:
                return Edges.of(i, np.roll(i, -1), 1.0, gen)
            return Edges.of(i[:-1], i[1:], 1.0, gen)
        if kind == "star":
            return Edges.of(np.zeros(max(m - 1, 0), dtype=np.int64), i[1:], 1.0, gen)
        degree = (2 if data.get("degree") is None else
                  self.integer(data["degree"], child_path(path, "degree"), minimum=1))
        seed = (1 if data.get("seed") is None else
                self.integer(data["seed"], child_path(path, "seed"), minimum=0))
        k = min(degree, m - 1)
        if m * k > MAX_EDGES:
            raise self.error(child_path(path, "degree"), f"the random graph would have "
                             f"{m * k} edges (more than {MAX_EDGES})", "lower degree")
        gen.update(degree=degree, seed=seed)
        if k == 0:
            return Edges.of(np.zeros(0), np.zeros(0), 1.0, gen)
        draws = _random_senders(np.random.default_rng(seed), m, k)       # m x k, not i
        recv = np.repeat(i, k)
        send = draws.ravel()
        keys = (send * m + recv if directed else
                np.minimum(send, recv) * m + np.maximum(send, recv))
        _, first = np.unique(keys, return_index=True)
        keep = np.sort(first)                 # the first of every duplicate, in draw order
        return Edges.of(send[keep], recv[keep], 1.0, gen)

    def check_reachable(self, path: str, agents: Team, graphs: Sequence[Graph],
                        hint: str | None = None, where: str = "") -> None:
        """Every agent must be reachable from the leader along from -> to edges of
        ``graphs`` (taken together)."""
        missing = unreached(len(agents), graphs)
        if missing:
            names = [agents.names[j] for j in missing[:11]]
            raise self.error(path, f"{len(missing)} agent(s) cannot be reached from the "
                             f"leader{where}: {shown_names(names)}",
                             hint or "add edges from reached agents towards them "
                             "(from -> to) or list them under graph.leader")


def _connected(kind: str | None, directed: bool, m: int) -> bool:
    """Whether a generated graph reaches every agent from any one: undirected kinds other
    than random, a directed ring of at least 3 agents and a directed complete graph."""
    if kind is None or kind == "random":
        return False
    return not directed or kind == "complete" or (kind == "ring" and m >= 3)


def _random_senders(rng: np.random.Generator, m: int, k: int) -> np.ndarray:
    """m x k senders, row i k distinct agents other than i. Up to LARGE_TEAM agents, row i
    is rng.choice(<agents other than i>, k, replace=False) drawn row by row (the graphs
    chainsym always made); above, one vectorised draw: k uniform choices per row among
    the m - 1 others, the rows with a repeat drawn again until none has one."""
    if m <= LARGE_TEAM:
        rows = np.stack([rng.choice(m - 1, size=k, replace=False) for _ in range(m)])
    else:
        rows = rng.integers(0, m - 1, size=(m, k))
        while True:
            s = np.sort(rows, axis=1)
            again = np.flatnonzero((s[:, 1:] == s[:, :-1]).any(axis=1))
            if not again.size:
                break
            rows[again] = rng.integers(0, m - 1, size=(again.size, k))
    rows = rows.astype(np.int64)
    return rows + (rows >= np.arange(m)[:, None])
