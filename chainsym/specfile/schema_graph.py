"""The communication graph of a spec: ``graph`` and the graphs of ``network.schedule``
(listed or generated edges, and the agents that hear the leader).

Undirected graphs store every edge once as ``(from, to, w)`` with ``Graph.directed`` False,
meaning ``a_{to,from} = a_{from,to} = w``; leader pins are sorted by agent index.
Reachability from the leader is checked over one graph (``graph`` without a schedule) or
over the union of the graphs in force (with a schedule, ``schema_network``).
"""

from __future__ import annotations

from collections import deque
from typing import Any, Mapping, Sequence

import numpy as np

from ..model.spec import Agent, Graph
from .schema_base import Reader, describe, did_you_mean
from .yamlsafe import child_path, index_path

GRAPH_KINDS = ("ring", "path", "complete", "star", "random")
MAX_EDGES = 10_000_000
_GRAPH_KEYS = ("directed", "edges", "kind", "degree", "seed", "leader")


def unreached(m: int, graphs: Sequence[Graph]) -> list[int]:
    """The agents (indices, in order) that the leader reaches in none of ``graphs`` taken
    together: a breadth-first search from the agents that hear the leader in any of them,
    along from -> to edges of any of them (both ways for an undirected graph)."""
    adjacency: list[list[int]] = [[] for _ in range(m)]
    reached = [False] * m
    queue: deque[int] = deque()
    for g in graphs:
        for a, b, _ in g.edges:
            adjacency[a].append(b)
            if not g.directed:
                adjacency[b].append(a)
        for j, _ in g.leader:
            if not reached[j]:
                reached[j] = True
                queue.append(j)
    while queue:
        a = queue.popleft()
        for b in adjacency[a]:
            if not reached[b]:
                reached[b] = True
                queue.append(b)
    return [i for i in range(m) if not reached[i]]


def shown_names(names: Sequence[str], limit: int = 10) -> str:
    """``names`` joined by commas, the first ``limit`` only (then ", ...")."""
    return ", ".join(names[:limit]) + (", ..." if len(names) > limit else "")


class GraphReader(Reader):
    """graph, and the graphs of network.schedule."""

    def agent_ref(self, value: Any, path: str, index: Mapping[str, int]) -> int:
        if not isinstance(value, str):
            raise self.error(path, f"expected an agent name, got {describe(value)}",
                             "write the agent's name (quote names that look like numbers)")
        if value not in index:
            raise self.error(path, f"unknown agent {value!r}",
                             did_you_mean(value, list(index), "agents"))
        return index[value]

    def graph(self, value: Any, path: str, agents: Sequence[Agent], reachable: bool = True,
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
        index = {a.name: i for i, a in enumerate(agents)}
        m = len(agents)
        if generated:
            kind = self.choice(data["kind"], child_path(path, "kind"), GRAPH_KINDS)
            for key in ("degree", "seed"):
                if kind != "random" and data.get(key) is not None:
                    raise self.error(child_path(path, key),
                                     f"{key} applies to kind: random only",
                                     f"remove {key} or use kind: random")
            edges = self.generated_edges(kind, m, directed, data, path)
        else:
            edges = self.edge_list(data["edges"], child_path(path, "edges"), index, directed)
        lpath = child_path(path, "leader")
        pins_raw = self.names_mapping(data["leader"], lpath, "agent names to weights")
        if not pins_raw:
            raise self.error(lpath, "no agent hears the leader",
                             "give at least one agent and its weight, e.g. {r1: 1.0}")
        pins = sorted((self.agent_ref(name, child_path(lpath, name), index),
                       self.number(w, child_path(lpath, name), positive=True))
                      for name, w in pins_raw.items())
        graph = Graph(directed=directed, edges=tuple(edges), leader=tuple(pins))
        if reachable:
            self.check_reachable(path, agents, [graph])
        return graph

    def edge_list(self, value: Any, path: str, index: Mapping[str, int],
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
                        path: str) -> list[tuple[int, int, float]]:
        """Edges of a ring, path, star, complete or random graph over agents in order."""
        kpath = child_path(path, "kind")
        if kind == "complete":
            size = m * (m - 1) // (1 if directed else 2)
            if size > MAX_EDGES:
                raise self.error(kpath, f"a complete graph on {m} agents has {size} edges "
                                 f"(more than {MAX_EDGES})", "use kind: random or ring")
            return [(i, j, 1.0) for i in range(m) for j in range(m)
                    if i != j and (directed or i < j)]
        if kind == "path":
            return [(i, i + 1, 1.0) for i in range(m - 1)]
        if kind == "ring":
            ring = [(i, i + 1, 1.0) for i in range(m - 1)]
            return ring + ([(m - 1, 0, 1.0)] if m >= 3 else [])
        if kind == "star":
            return [(0, j, 1.0) for j in range(1, m)]
        degree = (2 if data.get("degree") is None else
                  self.integer(data["degree"], child_path(path, "degree"), minimum=1))
        seed = (1 if data.get("seed") is None else
                self.integer(data["seed"], child_path(path, "seed"), minimum=0))
        k = min(degree, m - 1)
        if m * k > MAX_EDGES:
            raise self.error(child_path(path, "degree"), f"the random graph would have "
                             f"{m * k} edges (more than {MAX_EDGES})", "lower degree")
        rng = np.random.default_rng(seed)
        edges: list[tuple[int, int, float]] = []
        seen: set[tuple[int, int]] = set()
        for i in range(m):
            if k == 0:
                continue
            # Same draw as rng.choice(<agents other than i>, k, replace=False).
            for j in rng.choice(m - 1, size=k, replace=False):
                j = int(j) + (1 if j >= i else 0)
                key = (j, i) if directed else (min(i, j), max(i, j))
                if key not in seen:
                    seen.add(key)
                    edges.append((j, i, 1.0))
        return edges

    def check_reachable(self, path: str, agents: Sequence[Agent], graphs: Sequence[Graph],
                        hint: str | None = None, where: str = "") -> None:
        """Every agent must be reachable from the leader along from -> to edges of
        ``graphs`` (taken together)."""
        missing = [agents[i].name for i in unreached(len(agents), graphs)]
        if missing:
            raise self.error(path, f"{len(missing)} agent(s) cannot be reached from the "
                             f"leader{where}: {shown_names(missing)}",
                             hint or "add edges from reached agents towards them "
                             "(from -> to) or list them under graph.leader")
