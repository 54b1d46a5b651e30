"""The network of a run, planned from the spec alone (docs/math.md, section 13): which
graph is in force from which step, where a graph leaves agents out of the leader's reach,
what summary.json says about the network and how much memory the delay's history takes.

Nothing here runs an engine; the engines and the driver read the schedule from
``graphs_in_force`` and the links in CSR order (link p of a graph is its CSR entry p, the
receiver-major list of (receiver j, sender i) sorted by j then i; the leader's link to
agent j is link P + j).
"""

from __future__ import annotations

from ..model.limits import ring_buffer_bytes
from ..model.spec import Spec
from ..specfile.schema_graph import shown_names, unreached
from .graph import CSRGraph, build_csr

def graphs_in_force(spec: Spec, graph: CSRGraph | None = None) -> list[tuple[int, CSRGraph]]:
    """(first step, CSR graph) of ``graph`` (step 0) and of every network.schedule entry,
    in order: each holds from its step, all four RK4 stages, until the next one's.
    ``graph``: spec.graph's CSR when the caller has it already."""
    first = graph if graph is not None else build_csr(spec.graph, spec.m)
    out = [(0, first)]
    if spec.network is not None:
        made = {_content(spec.graph): first}      # a graph that comes back is built once
        for s in spec.network.schedule:
            key = _content(s.graph)
            if key not in made:
                made[key] = build_csr(s.graph, spec.m)
            out.append((s.step, made[key]))
    return out


def _content(graph) -> tuple:
    """What makes two graphs of a spec the same graph (their links, weights and pins)."""
    e = graph.edges
    return (graph.directed, tuple(graph.leader), e.src.tobytes(), e.dst.tobytes(),
            e.w.tobytes())


def switch_times(spec: Spec) -> list[float]:
    """The times the schedule's graphs take over (step dt of each entry), in order."""
    if spec.network is None:
        return []
    return [s.step * spec.simulation.dt for s in spec.network.schedule]


def _names(spec: Spec, missing) -> list[str]:
    return [spec.agents.names[int(j)] for j in missing]


def unreachable_intervals(spec: Spec) -> list[tuple[float, float, list[str]]]:
    """(t_start, t_end, agent names) for every stretch [t_start, t_end) whose graph in force
    leaves agents unreachable from the leader; t_end is the next switch or t_final."""
    dt, t_final = spec.simulation.dt, spec.simulation.t_final
    plan = graphs_in_force(spec)
    out = []
    reach: dict[int, object] = {}            # per distinct graph (graphs_in_force shares them)
    for r, (step, g) in enumerate(plan):
        if id(g) not in reach:
            reach[id(g)] = g.reachable()
        reached = reach[id(g)]
        if reached.all():
            continue
        end = plan[r + 1][0] * dt if r + 1 < len(plan) else t_final
        out.append((step * dt, end, _names(spec, (~reached).nonzero()[0])))
    return out


def network_warnings(spec: Spec) -> list[str]:
    """One warning per stretch of the run whose graph leaves agents out of the leader's
    reach (those agents track nothing meanwhile; the theorems do not cover switching)."""
    return [f"network: from t = {a:g} s to t = {b:g} s the graph in force leaves "
            f"{len(names)} agent(s) unreachable from the leader: {shown_names(names)}"
            for a, b, names in unreachable_intervals(spec)]


def joint_unreachable(spec: Spec) -> list[str]:
    """The agents the leader reaches in none of the graphs in force taken together (the
    loader refuses a spec with any)."""
    graphs = [spec.graph] + ([s.graph for s in spec.network.schedule] if spec.network else [])
    return _names(spec, unreached(spec.m, graphs))


def memory_bytes(spec: Spec, law: str) -> int:
    """Bytes of the delay's history for ``law``: 8 (D+1) 4 n m for the kinematic law, twice
    that for the dynamic laws, plus the leader's 8 (D+1) 8 n (docs/math.md, section 13);
    0 when there is no delay (the engines keep no history then) or the run uses the ideal
    exchange (no network, or one giving none of delay, loss, noise)."""
    net = spec.network
    if net is None or not net.exchanges or net.delay_steps(spec.simulation.dt) <= 0:
        return 0
    return ring_buffer_bytes(net.history_steps(spec.simulation.dt, spec.simulation.t_final),
                             spec.n, spec.m,
                             dynamic=law != "kinematic")


def message_count(spec: Spec, steps_done: int) -> int:
    """Messages of the first ``steps_done`` steps: four exchanges a step on every link of the
    graph in force (its directed links and one per agent that hears the leader)."""
    plan = graphs_in_force(spec)
    total = 0
    for r, (step, g) in enumerate(plan):
        end = plan[r + 1][0] if r + 1 < len(plan) else spec.simulation.steps
        k = max(0, min(end, steps_done) - step)
        total += 4 * k * (g.n_edges + int((g.b > 0).sum()))
    return total


def settings(spec: Spec) -> dict | None:
    """The network's settings for summary.json (None without a network block): the delay
    in s (null when not given) and in steps, loss, noise (null when not given), the seed,
    whether the run goes through the network exchange, and the schedule as
    [{t, step, directed, edges (count), links (directed), leader [[agent, b]]}]."""
    net = spec.network
    if net is None:
        return None
    names = spec.agents.names
    return {
        "delay": net.delay, "delay_steps": net.delay_steps(spec.simulation.dt),
        "loss": net.loss, "noise": net.noise, "seed": net.seed,
        "exchange": "network" if net.exchanges else "ideal",
        "schedule": [{"t": s.t, "step": s.step, "directed": s.graph.directed,
                      "edges": len(s.graph.edges),
                      "links": len(s.graph.edges) * (1 if s.graph.directed else 2),
                      "leader": [[names[j], w] for j, w in s.graph.leader]}
                     for s in net.schedule],
    }
