"""Outputs of a run: PNG plots, ``chainsym show`` rendering and the LaTeX report.

Attributes are imported on first use, so ``chainsym show`` does not pay for matplotlib.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "write_plots": "plots",
    "make_figures": "plots",
    "select_agents": "plots",
    "render": "show",
    "latex_document": "latex",
    "compile_pdf": "latex",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
