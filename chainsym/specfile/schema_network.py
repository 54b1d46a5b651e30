"""The network part of a spec: delay, loss, noise, their seed and the switching schedule
(docs/spec.md, "network"; the exact rules are docs/math.md, section 13).

Read after ``simulation``: the delay must be a whole number of steps and every switch falls
on a step of the run. Without a schedule the top-level graph alone must let the leader reach
every agent (``schema_graph``); with one, each graph may leave agents out as long as all of
them together reach every agent.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from ..model.limits import MAX_RING_BYTES, ring_buffer_bytes
from ..model.spec import Agent, Graph, Model, Network, Simulation, Switch
from .schema_graph import MAX_EDGES, GraphReader
from .yamlsafe import child_path, index_path

NETWORK_KEYS = ("delay", "loss", "noise", "seed", "schedule")
MAX_SWITCHES = 100_000
#: switch times and delays are matched to steps of dt within this fraction of a step
STEP_TOLERANCE = 1e-9


_ENTRY_HINTS = {k: "write t: the time (s) from which this graph is in force"
                for k in ("time", "at", "from", "start", "t_start")}


def switch_step(t: float, dt: float) -> int:
    """The first step index k whose start k dt is at or after t (up to 1e-9 dt)."""
    return max(0, math.ceil(t / dt - STEP_TOLERANCE))


def scheduled(top: Any) -> bool:
    """Whether the spec document gives a network.schedule (then the top-level graph need
    not reach every agent on its own)."""
    net = top.get("network") if isinstance(top, dict) else None
    return isinstance(net, dict) and net.get("schedule") is not None


def _fmt(v: float) -> str:
    return f"{v:.12g}"


class NetworkReader(GraphReader):
    """network: delay, loss, noise, seed and schedule."""

    def network(self, value: Any, path: str, agents: Sequence[Agent], graph: Graph,
                simulation: Simulation, model: Model) -> Network:
        data = self.mapping(value, path, optional=NETWORK_KEYS)
        dt = simulation.dt
        delay = None
        if data.get("delay") is not None:
            delay = self.delay(data["delay"], child_path(path, "delay"), dt, model,
                               len(agents), simulation.t_final)
        loss = None
        if data.get("loss") is not None:
            lpath = child_path(path, "loss")
            loss = self.number(data["loss"], lpath)
            if not 0.0 <= loss <= 1.0:
                raise self.error(lpath, f"loss must be a probability in [0, 1], got {loss!r}",
                                 "give e.g. loss: 0.1 (0: no message is lost, 1: every "
                                 "message after the first is lost)")
        noise = None
        if data.get("noise") is not None:
            npath = child_path(path, "noise")
            noise = self.number(data["noise"], npath)
            if noise < 0:
                raise self.error(npath, f"noise is a standard deviation and must be >= 0, "
                                 f"got {noise!r}", "give e.g. noise: 1.0e-3 (0: no noise)")
        seed = 0
        if data.get("seed") is not None:
            seed = self.integer(data["seed"], child_path(path, "seed"), minimum=0,
                                maximum=2 ** 63 - 1)
        schedule: tuple[Switch, ...] = ()
        if data.get("schedule") is not None:
            spath = child_path(path, "schedule")
            schedule = self.schedule(data["schedule"], spath, agents, simulation)
            self.check_reachable(spath, agents, [graph] + [s.graph for s in schedule],
                                 hint="add edges towards them (from -> to) in graph or in a "
                                 "schedule entry, or let them hear the leader in one",
                                 where=" in graph and the network.schedule graphs together")
        return Network(delay=delay, loss=loss, noise=noise, seed=seed, schedule=schedule)

    def delay(self, value: Any, path: str, dt: float, model: Model, m: int,
              t_final: float) -> float:
        """network.delay: >= 0 and a whole number of steps (relative tolerance 1e-9), with
        a history that fits in MAX_RING_BYTES (a delay longer than the run keeps the run's
        steps + 1, Network.history_steps)."""
        delay = self.number(value, path)
        if delay < 0:
            raise self.error(path, f"delay must be >= 0 s, got {delay!r}",
                             f"give a whole number of steps of dt = {_fmt(dt)} s, e.g. "
                             f"{_fmt(50 * dt)} (0: no delay)")
        ratio = delay / dt
        steps = round(ratio)
        if abs(ratio - steps) > STEP_TOLERANCE * max(1.0, ratio):
            lo, hi = math.floor(ratio), math.floor(ratio) + 1
            raise self.error(path, f"delay = {delay!r} s is not a whole number of steps of "
                             f"dt = {_fmt(dt)} s ({ratio:.6g} steps)",
                             f"use {_fmt(lo * dt)} or {_fmt(hi * dt)} ({lo} or {hi} steps)")
        kept = min(steps, int(round(t_final / dt)) + 1)
        size = ring_buffer_bytes(kept, model.n, m, dynamic=model.is_form_a)
        if size > MAX_RING_BYTES:
            raise self.error(path, f"a delay of {kept} steps for {m} agents needs a history "
                             f"of about {size / 1024 ** 3:.3g} GiB (more than "
                             f"{MAX_RING_BYTES / 1024 ** 3:g} GiB)",
                             "lower the delay, raise dt or use fewer agents")
        return delay

    def schedule(self, value: Any, path: str, agents: Sequence[Agent],
                 simulation: Simulation) -> tuple[Switch, ...]:
        """network.schedule: graphs in force from their t on, t strictly increasing in
        (0, t_final), each on its own step (neither step 0 nor the run's end)."""
        items = self.seq(value, path, min_len=1, max_len=MAX_SWITCHES,
                         what="schedule entries {t: ..., edges or kind: ..., leader: ...}")
        dt, t_final = simulation.dt, simulation.t_final
        steps = simulation.steps
        out: list[Switch] = []
        edges = 0
        for r, item in enumerate(items):
            epath = index_path(path, r)
            graph = self.graph(item, epath, agents, reachable=False, extra=("t",),
                               hints=_ENTRY_HINTS)
            tpath = child_path(epath, "t")
            if item.get("t") is None:
                raise self.error(tpath, "missing required key 't'",
                                 f"add t: ... (s) to {epath}: the time this graph starts")
            t = self.number(item["t"], tpath)
            if t <= 0:
                raise self.error(tpath, f"t must be > 0, got {t!r}",
                                 "graph is in force from t = 0; give a later t, or make "
                                 "this graph the top-level graph")
            if t >= t_final:
                raise self.error(tpath, f"t = {t!r} is not before simulation.t_final = "
                                 f"{t_final!r}", "give t < t_final, or drop the entry")
            if out and t <= out[-1].t:
                raise self.error(tpath, f"schedule entries are out of order: t = {t!r} "
                                 f"comes after t = {out[-1].t!r} ({index_path(path, r - 1)})",
                                 "sort the entries by t (each t later than the one before)")
            step = switch_step(t, dt)
            if step == 0:
                raise self.error(tpath, f"t = {t!r} falls on step 0, where graph is in force",
                                 f"give t >= dt = {_fmt(dt)}, or make this graph the "
                                 "top-level graph")
            if step >= steps:
                raise self.error(tpath, f"t = {t!r} falls on step {step}, the end of the run "
                                 f"(t_final = {t_final!r})",
                                 f"give t <= {_fmt((steps - 1) * dt)}, or drop the entry")
            if out and step == out[-1].step:
                raise self.error(tpath, f"t = {t!r} falls on step {step} (t = "
                                 f"{_fmt(step * dt)} s), like the entry at t = {out[-1].t!r} "
                                 f"({index_path(path, r - 1)})",
                                 f"switches happen at whole steps of dt = {_fmt(dt)} s: space "
                                 "the entries at least one step apart, or drop one")
            edges += len(graph.edges)
            if edges > MAX_EDGES:
                raise self.error(epath, f"the schedule's graphs have more than {MAX_EDGES} "
                                 "edges in all", "give fewer or sparser graphs")
            out.append(Switch(t=t, step=step, graph=graph))
        return tuple(out)
