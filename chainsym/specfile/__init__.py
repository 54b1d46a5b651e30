"""Spec loading: safe YAML -> validated, immutable ``Spec``.

``load_spec(path)`` and ``load_spec_text(text)`` raise ``SpecError`` (path, line, message,
hint) for every problem in the input; ``parse_expr_safe`` is the expression parser they use.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..model.spec import Spec

__all__ = ["load_spec", "load_spec_text", "parse_expr_safe", "Spec", "Located"]

# imported on first use: the package's submodules (bundled, yamlsafe) are reachable without
# SymPy, which the expression parser and the Spec records import
_LAZY = {"parse_expr_safe": (".expr", "parse_expr_safe"), "Spec": ("..model.spec", "Spec"),
         "build_spec": (".schema", "build_spec"), "Located": (".yamlsafe", "Located"),
         "read_yaml_file": (".yamlsafe", "read_yaml_file"),
         "read_yaml_text": (".yamlsafe", "read_yaml_text")}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module, __name__), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def load_spec(path: str | os.PathLike[str], changes: dict | None = None) -> Spec:
    """Read, validate and build the spec in the YAML file at ``path``; ``changes``
    ({dotted path: value}) are applied to the document before it is validated (so that a
    command-line --t-final can bring a run the file's own limits refuse within them)."""
    from .schema import build_spec
    from .yamlsafe import read_yaml_file
    source = os.fspath(path)
    located = read_yaml_file(source)
    if changes:
        from .paths import set_path
        for key, value in changes.items():
            set_path(located.data, key, value)
    return _checked(build_spec(located, source=source))


def load_spec_text(text: str, source: str = "<string>") -> Spec:
    """Validate and build a spec from YAML ``text``; ``source`` names it in ``Spec.source``."""
    from .schema import build_spec
    from .yamlsafe import read_yaml_text
    return _checked(build_spec(read_yaml_text(text), source=source))


def _checked(spec: Spec) -> Spec:
    """The spec, after a ChainsymWarning for the settings no law of its form reads (a form-B
    spec has the kinematic law only: its K, Gamma, a_hat0, a_bar, gamma_a, boundary_layer
    change nothing). A form-A spec may hold every law's settings: --law picks the law, and
    with_values and sweep name what that law leaves unused."""
    if spec.is_form_a or not isinstance(spec.document, dict):
        return spec
    from ..model.usage import warn_unused
    doc = spec.document
    paths = [f"controller.{k}" for k in (doc.get("controller") or {})]
    team = doc.get("team") or {}
    for k, agent in enumerate(team.get("agents") or []):
        if isinstance(agent, dict):
            paths += [f"team.agents.{k}.{f}" for f in agent]
    if isinstance(team.get("defaults"), dict):
        paths += [f"team.defaults.{f}" for f in team["defaults"]]
    warn_unused(paths, "kinematic", spec.form, f"{spec.source}", stacklevel=4)
    return spec


def build_document(document: dict, source: str = "<document>") -> Spec:
    """Validate and build a spec from an already-parsed document (plain dicts and lists,
    as ``Spec.document`` holds); errors carry no line numbers."""
    from .schema import build_spec
    from .yamlsafe import Located
    return build_spec(Located(document, {}), source=source)
