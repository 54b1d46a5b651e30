"""The team and leader parts of a spec: the agents (listed or counted, read by
schema_agents.py) and the leader's path. The communication graph is read by
``schema_graph``.
"""

from __future__ import annotations

from typing import Any

from ..model.spec import Leader, Model
from ..model.symbols import T_SYM
from .schema_agents import FORMATION_KINDS, MAX_AGENTS, AgentReader, formation_offsets  # noqa: F401
from .schema_graph import GRAPH_KINDS, MAX_EDGES, GraphReader  # noqa: F401
from .yamlsafe import child_path


class TeamReader(AgentReader, GraphReader):
    """team (schema_agents.py), graph (schema_graph.py) and leader."""

    # ---------------------------------------------------------------------------- leader

    def leader(self, value: Any, path: str, model: Model) -> Leader:
        form_a = model.is_form_a
        init_key, other_key = ("q0", "x0") if form_a else ("x0", "q0")
        data = self.mapping(value, path, required=(init_key, "velocities"),
                            hints={other_key: f"form {model.form} leaders give {init_key}"})
        dim = model.nq
        init = self.numbers(data[init_key], child_path(path, init_key), dim,
                            what="initial values")
        names = model.velocities if form_a else ("v1", "v2")
        vpath = child_path(path, "velocities")
        vel = self.mapping(data["velocities"], vpath, required=names,
                           what=f"a mapping {{{names[0]}: ..., {names[1]}: ...}}")
        allowed = {"t": T_SYM}
        return Leader(init=init, velocities=tuple(
            self.expr(vel[v], child_path(vpath, v), allowed) for v in names))
