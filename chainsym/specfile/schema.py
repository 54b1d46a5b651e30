"""Validation of plain spec data (from ``yamlsafe``) into the dataclasses of ``model``.

The rules are those of ``docs/spec.md``. Every problem is a ``SpecError`` carrying the YAML
path, the line it sits on, a one-line message and a hint. Conventions:

* An optional key given as ``null`` counts as absent (its default applies).
* Parameter order is the spec's (a semantic order: it is the order of ``Agent.parameters``);
  disturbances keep declaration order; form-B uncertainties are sorted by component; leader
  pins are sorted by agent index, so reordering mapping keys elsewhere never changes the hash.
* Undirected graphs store every edge once as ``(from, to, w)`` with ``Graph.directed`` False,
  meaning ``a_{to,from} = a_{from,to} = w``.
* Form-B uncertainty expressions use x1..xn and t only; form-B parameters are stored (and
  overridable per agent) but not usable in expressions.
"""

from __future__ import annotations

import re

from ..model.spec import Spec
from .schema_base import describe
from .schema_model import ModelReader
from .schema_network import NetworkReader, scheduled
from .schema_plant import PlantReader
from .schema_run import RunReader
from .schema_team import TeamReader
from .yamlsafe import Located

FORMAT = "chainsym/1"

# Names are matched with fullmatch: "$" alone would accept a trailing newline
# ("paper-unicycle\n" would name a cache folder with a newline in it).
_SPEC_NAME_RE = re.compile(r"[a-z0-9_-]{1,64}")

_TOP_KEYS = ("format", "name", "description", "model", "team", "graph", "leader",
             "controller", "simulation", "network", "plant")
_OPTIONAL_TOP_KEYS = ("description", "network", "plant")


def build_spec(located: Located, source: str = "") -> Spec:
    """Validate ``located.data`` and build the immutable ``Spec``."""
    return _Builder(located).spec(source)


class _Builder(ModelReader, RunReader, TeamReader, NetworkReader, PlantReader):
    """One spec's validation: the top level here, the parts in the readers it combines."""

    def spec(self, source: str) -> Spec:
        top = self.loc.data
        if not isinstance(top, dict):
            raise self.error("", f"the spec must be a mapping, got {describe(top)}",
                             f"start the file with format: {FORMAT}")
        if "format" not in top or top["format"] is None:
            raise self.error("format", "missing required key 'format'",
                             f"add format: {FORMAT} at the top")
        if top["format"] != FORMAT:
            raise self.error("format", f"unsupported format {describe(top['format'])}",
                             f"write format: {FORMAT}")
        self.mapping(top, "", required=[k for k in _TOP_KEYS if k not in _OPTIONAL_TOP_KEYS],
                     optional=_OPTIONAL_TOP_KEYS)
        name = self.string(top["name"], "name")
        if not _SPEC_NAME_RE.fullmatch(name):
            raise self.error("name", f"invalid name {name[:70]!r}",
                             "use 1-64 characters from a-z, 0-9, _ and -")
        description = top.get("description")
        description = "" if description is None else self.string(description, "description")
        model = self.model(top["model"], "model")
        controller, defaults = self.controller(top["controller"], "controller", model)
        agents = self.team(top["team"], "team", model, defaults)
        if model.is_form_a:
            self.check_physical(model, agents, top["team"])
        # with a schedule, reachability is demanded of all the graphs together (network)
        graph = self.graph(top["graph"], "graph", agents, reachable=not scheduled(top))
        leader = self.leader(top["leader"], "leader", model)
        simulation = self.simulation(top["simulation"], "simulation", model, len(agents))
        network = (None if top.get("network") is None else
                   self.network(top["network"], "network", agents, graph, simulation, model))
        plant = None if top.get("plant") is None else self.plant(top["plant"], "plant")
        return Spec(format=FORMAT, name=name, description=description, model=model,
                    agents=agents, graph=graph, leader=leader, controller=controller,
                    simulation=simulation, safety_distance=self.safety_distance,
                    network=network, plant=plant, source=source, document=top)
