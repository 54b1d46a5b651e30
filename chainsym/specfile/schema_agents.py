"""The team part of a spec: the agents, listed or counted, as one array-backed ``Team``.

A count team (``team: {count: N, initial: {seed, box}}``) is made as arrays: its initial
states are one draw of N x dim uniform values, its shared values are broadcast rows, its
domain check is vectorised and its formation offsets are evaluated over arrays. A listed
team is read agent by agent (its length is bounded by the YAML reader's limits).
"""

from __future__ import annotations

import math
import re
from dataclasses import replace
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import SpecError
from ..model.physical import check_mass_and_input
from ..model.spec import Agent, FormA, Model
from ..model.symbols import sym
from ..model.team import LARGE_TEAM, CountNames, Team
from .schema_base import Reader, did_you_mean
from .yamlsafe import child_path, index_path

FORMATION_KINDS = ("line", "grid", "circle")
MAX_AGENTS = 1_000_000

# Names are matched with fullmatch: "$" alone would accept a trailing newline.
_AGENT_NAME_RE = re.compile(r"[A-Za-z0-9_-]{1,64}")


def formation_offsets(kind: str, spacing: float, m: int) -> np.ndarray:
    """Body-frame offsets (a ahead, b to the left) of m robots (m x 2), centred on the
    leader: line abreast, a grid of ceil(sqrt(m)) columns, or a circle whose neighbours are
    ``spacing`` apart."""
    k = np.arange(m, dtype=float)
    if kind == "line":
        return np.stack([np.zeros(m), (k - (m - 1) / 2) * spacing], axis=1)
    if kind == "grid":
        cols = int(math.ceil(math.sqrt(m)))
        rows = (m + cols - 1) // cols
        i = np.arange(m)
        return np.stack([-((i // cols) - (rows - 1) / 2) * spacing,
                         ((i % cols) - (cols - 1) / 2) * spacing], axis=1)
    if m == 1:
        return np.zeros((1, 2))
    r = spacing / (2 * math.sin(math.pi / m))
    if m <= LARGE_TEAM:           # the scalar formula, as chainsym always computed it
        return np.array([(r * math.cos(2 * math.pi * j / m), r * math.sin(2 * math.pi * j / m))
                         for j in range(m)])
    return np.stack([r * np.cos(2 * np.pi * k / m), r * np.sin(2 * np.pi * k / m)], axis=1)


class AgentReader(Reader):
    """team: the agents (listed or counted), their physical checks."""

    def team(self, value: Any, path: str, model: Model, defaults: dict[str, Any]) -> Team:
        data = self.names_mapping(value, path, "team fields")
        data = dict(data)
        self.safety_distance = None
        if data.get("safety_distance") is not None:
            self.safety_distance = self.number(data["safety_distance"],
                                               child_path(path, "safety_distance"),
                                               positive=True)
        data.pop("safety_distance", None)
        formation = data.pop("formation", None)
        if formation is not None and "count" not in data:
            raise self.error(child_path(path, "formation"),
                             "formation generates the offsets of a count team",
                             "use team.count + team.initial with it, or give each listed "
                             "agent its own offset")
        if "agents" in data and ("count" in data or "initial" in data):
            extra = "count" if "count" in data else "initial"
            raise self.error(child_path(path, extra), f"team gives both agents and {extra}",
                             "use either agents or count + initial")
        if "agents" in data or "count" not in data:
            self.mapping(data, path, required=("agents",),
                         hints={"initial": "initial goes with count"})
            return Team.from_agents(self.agent_list(data["agents"],
                                                    child_path(path, "agents"), model,
                                                    defaults))
        self.mapping(data, path, required=("count", "initial"))
        team = self.counted_agents(data, path, model, defaults)
        if formation is not None:
            offsets = self.formation(formation, child_path(path, "formation"), model,
                                     team.m)
            gen = dict(team.generator or {})
            gen["formation"] = [formation.get("kind"), repr(float(formation["spacing"]))]
            team = replace(team, offset=offsets, generator=gen)
        return team

    def formation(self, value: Any, path: str, model: Model, m: int) -> np.ndarray:
        """team.formation {kind, spacing}: body-frame offsets (a, b) of the leader, mapped
        to chained offsets c = x(q_ab) - x(0), q_ab the configuration at position (a, b),
        heading 0 and every other coordinate 0 (docs/math.md, section 10); m x n."""
        data = self.mapping(value, path, required=("kind", "spacing"))
        kind = self.choice(data["kind"], child_path(path, "kind"), FORMATION_KINDS)
        s = self.number(data["spacing"], child_path(path, "spacing"), positive=True)
        if not model.is_form_a or model.position is None or model.heading is None:
            raise self.error(path, "formation needs the model's position and heading",
                             "declare model.position: [X, Y] and model.heading: theta (form "
                             "A), or give each agent an offset in chained coordinates")
        if not model.chained_given:
            raise self.error(path, "formation needs model.chained.state: the offsets are "
                             "mapped to chained coordinates when the spec is read, before "
                             "the derivation finds a transform",
                             "give model.chained.state (chainsym show SPEC chained_state "
                             "prints the one found), or give each agent an offset")
        body = formation_offsets(kind, s, m)
        subs0 = {sym(q): 0 for q in model.configuration}
        subs0.update({sym(p): v for p, v in model.parameters})
        x0 = [float(e.subs(subs0)) for e in model.chained_state]
        ix, iy = model.position
        if m <= LARGE_TEAM:
            out = []
            for a, b in body.tolist():
                subs = dict(subs0)
                subs[sym(model.configuration[ix])] = a
                subs[sym(model.configuration[iy])] = b
                out.append([float(e.subs(subs)) - x0[k]
                            for k, e in enumerate(model.chained_state)])
            return np.array(out, dtype=float).reshape(m, model.n)
        from ..model.evaluate import tree_function
        args = [sym(q) for q in model.configuration] + [sym(p) for p, _ in model.parameters]
        vals: list[Any] = [0.0] * model.nq + [v for _, v in model.parameters]
        vals[ix], vals[iy] = body[:, 0], body[:, 1]
        cols = [np.broadcast_to(np.asarray(tree_function(args, e)(*vals), dtype=float), (m,))
                - x0[k] for k, e in enumerate(model.chained_state)]
        return np.stack(cols, axis=1)

    def default_eps(self, defaults: dict[str, Any], where: str) -> tuple[float, ...]:
        """controller.eps, required when an agent (at ``where``) gives none."""
        eps = defaults["eps"]
        if eps is None:
            raise self.error("controller.eps", "missing required key 'eps'",
                             f"give controller.eps, or an eps for every agent "
                             f"({where} has none)")
        return eps

    def inertia_values(self, model: Model, defaults: dict[str, Any],
                       data: Mapping[str, Any], path: str
                       ) -> tuple[tuple[float, ...] | None, tuple[float, ...] | None]:
        """(a_hat0, a_bar) of one agent: its own values, the controller's, or defaults."""
        if not model.is_form_a:
            return None, None
        p = len(model.inertia_parameters)
        what = "values (one per inertia parameter)"
        own = {k: (None if data.get(k) is None else
                   self.numbers(data[k], child_path(path, k), p, what=what))
               for k in ("a_hat0", "a_bar")}
        base = dict(model.parameters)
        a_bar = (own["a_bar"] or defaults["a_bar"]
                 or tuple(base[name] for name in model.inertia_parameters))
        a_hat0 = own["a_hat0"] or defaults["a_hat0"] or a_bar
        return a_hat0, a_bar

    def agent_list(self, value: Any, path: str, model: Model,
                   defaults: dict[str, Any]) -> tuple[Agent, ...]:
        items = self.seq(value, path, min_len=1, max_len=MAX_AGENTS, what="agents")
        form_a = model.is_form_a
        init_key, other_key = ("q0", "x0") if form_a else ("x0", "q0")
        dim = model.nq
        optional = (["parameters", "eps", "beta0", "offset"]
                    + (["a_hat0", "a_bar"] if form_a else []))
        hints = {other_key: f"form {model.form} agents give {init_key}"}
        if not form_a:
            hints.update({k: f"{k} applies to form A models only" for k in ("a_hat0", "a_bar")})
        param_names = list(model.parameter_names)
        base = dict(model.parameters)
        seen: dict[str, str] = {}
        agents = []
        for i, item in enumerate(items):
            apath = index_path(path, i)
            data = self.mapping(item, apath, required=("name", init_key), optional=optional,
                                hints=hints, what="an agent mapping {name: ..., "
                                f"{init_key}: [...]}}")
            npath = child_path(apath, "name")
            name = self.string(data["name"], npath)
            if not _AGENT_NAME_RE.fullmatch(name):
                raise self.error(npath, f"invalid agent name {name[:70]!r}",
                                 "use 1-64 characters from A-Z, a-z, 0-9, _ and -")
            if name in seen:
                raise self.error(npath, f"duplicate agent name {name!r} (also at "
                                 f"{seen[name]})", "give every agent its own name")
            seen[name] = npath
            init = self.numbers(data[init_key], child_path(apath, init_key), dim,
                                what="initial values")
            self.check_in_domain(model, name, init, child_path(apath, init_key))
            params = dict(base)
            ppath = child_path(apath, "parameters")
            if data.get("parameters") is not None:
                for key, val in self.names_mapping(data["parameters"], ppath,
                                                   "parameter values").items():
                    sub = child_path(ppath, key)
                    if key not in base:
                        raise self.error(sub, f"{key!r} is not a model parameter",
                                         did_you_mean(key, param_names, "parameters"))
                    params[key] = self.number(val, sub)
            if data.get("eps") is not None:
                eps = self.eps(data["eps"], child_path(apath, "eps"), model.n)
            else:
                eps = self.default_eps(defaults, apath)
            beta0 = ((0.0,) * (model.n - 2) if data.get("beta0") is None else
                     self.numbers(data["beta0"], child_path(apath, "beta0"), model.n - 2))
            a_hat0, a_bar = self.inertia_values(model, defaults, data, apath)
            offset = (None if data.get("offset") is None else
                      self.numbers(data["offset"], child_path(apath, "offset"), model.n,
                                   what="numbers (one per chained state)"))
            agents.append(Agent(name=name, init=init, beta0=beta0,
                                parameters=tuple(params[p] for p in param_names), eps=eps,
                                a_hat0=a_hat0, a_bar=a_bar, offset=offset))
        return tuple(agents)

    def check_in_domain(self, model: Model, who: str, init: Sequence[float],
                        path: str) -> None:
        """An initial state outside model.domain is an input error naming the variable."""
        for k, lo, hi, var in model.domain_indices:
            if not lo <= init[k] <= hi:
                raise self.error(index_path(path, k), f"agent {who} starts outside the "
                                 f"model's domain: {var} = {init[k]:g} is not in "
                                 f"[{lo:g}, {hi:g}]", f"start {who} inside model.domain or "
                                 "widen the domain where the model holds")

    def counted_agents(self, data: dict[str, Any], path: str, model: Model,
                       defaults: dict[str, Any]) -> Team:
        count = self.integer(data["count"], child_path(path, "count"), minimum=1,
                             maximum=MAX_AGENTS)
        ipath = child_path(path, "initial")
        initial = self.mapping(data["initial"], ipath, required=("seed", "box"))
        seed = self.integer(initial["seed"], child_path(ipath, "seed"), minimum=0)
        dim = model.nq
        bpath = child_path(ipath, "box")
        what = ("[lo, hi] pairs (one per configuration component)" if model.is_form_a
                else "[lo, hi] pairs (one per chained state)")
        rows = self.seq(initial["box"], bpath, length=dim, what=what)
        lo, hi = [], []
        for i, pair in enumerate(rows):
            sub = index_path(bpath, i)
            a, b = self.numbers(pair, sub, 2, what="numbers [lo, hi]")
            if a > b:
                raise self.error(sub, f"box lower bound {a} exceeds upper bound {b}",
                                 "write [lo, hi] with lo <= hi")
            lo.append(a)
            hi.append(b)
        eps = self.default_eps(defaults, child_path(path, "count"))
        states = np.random.default_rng(seed).uniform(np.array(lo), np.array(hi),
                                                     size=(count, dim))
        states.flags.writeable = False
        self.check_box_in_domain(model, states, bpath)
        a_hat0, a_bar = self.inertia_values(model, defaults, {}, path)

        def rows_of(values: Sequence[float] | None) -> np.ndarray | None:
            if values is None:
                return None
            return np.broadcast_to(np.asarray(values, dtype=float)[None, :],
                                   (count, len(values)))
        generator = {"count": count, "seed": seed,
                     "box": [[repr(a), repr(b)] for a, b in zip(lo, hi)]}
        return Team(names=CountNames(count), init=states,
                    beta0=rows_of((0.0,) * (model.n - 2)),
                    parameters=rows_of(tuple(v for _, v in model.parameters)),
                    eps=rows_of(eps), a_hat0=rows_of(a_hat0), a_bar=rows_of(a_bar),
                    generator=generator)

    def check_box_in_domain(self, model: Model, states: np.ndarray, path: str) -> None:
        """check_in_domain for every row of ``states`` at once (the first agent outside)."""
        bad = np.zeros(states.shape[0], dtype=bool)
        for k, lo, hi, _ in model.domain_indices:
            col = states[:, k]
            bad |= ~((lo <= col) & (col <= hi))
        if bad.any():
            i = int(np.argmax(bad))
            self.check_in_domain(model, f"r{i + 1}", states[i], path)

    def check_physical(self, model: FormA, agents: Team, team: Any) -> None:
        """M symmetric positive definite and B regular at the model's and every agent's
        parameter values (a zero or negative mass, a zero wheel radius)."""
        defaults = tuple(v for _, v in model.parameters)
        sets = [("model.dynamics.mass_matrix", defaults, "the model's parameter values")]
        listed = isinstance(team, dict) and "agents" in team
        P = agents.parameters
        if agents.m and P.strides[0] != 0:
            _, first = np.unique(P, axis=0, return_index=True)
            for i in np.sort(first).tolist():
                vals = tuple(P[i].tolist())
                if vals != defaults:
                    path = f"team.agents[{i}].parameters" if listed else "team"
                    sets.append((path, vals, f"agent {agents.names[i]}'s parameters"))
        try:
            check_mass_and_input(model, sets)
        except SpecError as exc:
            raise self.error(exc.path, exc.message, exc.hint) from None
