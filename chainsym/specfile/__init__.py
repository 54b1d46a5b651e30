"""Spec loading: safe YAML -> validated, immutable ``Spec``.

``load_spec(path)`` and ``load_spec_text(text)`` raise ``SpecError`` (path, line, message,
hint) for every problem in the input; ``parse_expr_safe`` is the expression parser they use.
"""

from __future__ import annotations

import os

from .expr import parse_expr_safe
from ..model.spec import Spec
from .schema import build_spec
from .yamlsafe import Located, read_yaml_file, read_yaml_text

__all__ = ["load_spec", "load_spec_text", "parse_expr_safe", "Spec", "Located"]


def load_spec(path: str | os.PathLike[str]) -> Spec:
    """Read, validate and build the spec in the YAML file at ``path``."""
    source = os.fspath(path)
    return build_spec(read_yaml_file(source), source=source)


def load_spec_text(text: str, source: str = "<string>") -> Spec:
    """Validate and build a spec from YAML ``text``; ``source`` names it in ``Spec.source``."""
    return build_spec(read_yaml_text(text), source=source)


def build_document(document: dict, source: str = "<document>") -> Spec:
    """Validate and build a spec from an already-parsed document (plain dicts and lists,
    as ``Spec.document`` holds); errors carry no line numbers."""
    return build_spec(Located(document, {}), source=source)
