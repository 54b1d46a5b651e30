"""Dotted paths into a spec document, and a spec rebuilt with values changed.

A path names one field of the YAML document: ``controller.eps``, ``simulation.t_final``,
``team.initial.seed``, ``model.parameters.m``; list entries by index (``team.agents.0.eps``)
or, for ``team.agents``, by agent name (``team.agents.r2.q0``). ``with_values`` applies the
changes to a copy of the document the spec was loaded from and validates the result like any
spec, so a changed spec means exactly what the same YAML file would: an agent without its
own ``eps`` follows a change of ``controller.eps``, one with its own keeps it.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING, Any, Mapping

from ..errors import SpecError
if TYPE_CHECKING:
    from ..model.spec import Spec


def split_path(path: object) -> list[str]:
    if not isinstance(path, str) or not path or any(not p for p in path.split(".")):
        raise SpecError(str(path) or "<path>", "not a dotted path",
                        "write a path such as controller.eps or team.initial.seed")
    return path.split(".")


def _child(node: Any, key: str, path: str, create: bool) -> tuple[Any, Any]:
    """(container, key) of ``key`` inside ``node``; mappings may gain a missing key."""
    if isinstance(node, dict):
        if key not in node and not create:
            node[key] = {}
        return node, key
    if isinstance(node, list):
        if key.lstrip("-").isdigit():
            if key.startswith("-"):            # one field, one path: no counting from the end
                raise SpecError(path, f"index {key[:20]} is negative: indices count from 0",
                                f"use an index from 0 to {len(node) - 1}")
            i = int(key) if len(key) <= 18 else len(node)
            if not i < len(node):
                raise SpecError(path, f"index {key[:20]} is out of range: the list has "
                                f"{len(node)} entries", f"use an index from 0 to {len(node) - 1}")
            return node, i
        named = [i for i, e in enumerate(node) if isinstance(e, dict) and e.get("name") == key]
        if named:
            return node, named[0]
        raise SpecError(path, f"no entry named '{key}' in this list",
                        "use an index (e.g. team.agents.0) or an agent's name")
    raise SpecError(path, "this part of the spec is a single value, not a mapping or list",
                    "shorten the path to the field itself")


def set_path(document: dict, path: str, value: Any) -> None:
    """Set the field at ``path`` of ``document`` (in place)."""
    parts = split_path(path)
    node: Any = document
    for k, key in enumerate(parts):
        here = ".".join(parts[:k + 1])
        last = k == len(parts) - 1
        container, slot = _child(node, key, here, create=last)
        if last:
            container[slot] = copy.deepcopy(value)
        else:
            node = container[slot]
            if node is None:
                container[slot] = node = {}


def with_values(spec: Spec, values: Mapping[str, Any]) -> Spec:
    """A new validated Spec: ``spec``'s document with each path set to its value."""
    from .schema import build_spec
    from .yamlsafe import Located
    if spec.document is None:
        raise SpecError("<spec>", "this Spec was not loaded from a document",
                        "load it with chainsym.load_spec")
    if not isinstance(values, Mapping):
        raise SpecError("<values>", f"expected a mapping of paths to values, got "
                        f"{type(values).__name__}", "pass e.g. {'controller.eps': 0.4}")
    doc = copy.deepcopy(spec.document)
    for path, value in values.items():
        set_path(doc, path, value)
    new = build_spec(Located(doc, {}), source=spec.source)   # as specfile.build_document
    from ..model.usage import warn_unused
    warn_unused([p for p in values if isinstance(p, str)], new.controller.law, new.form,
                "with_values")
    return new
