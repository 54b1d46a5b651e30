"""The engine of an artifact: the compiled driver or CasADi's interpreter, chosen by the
artifact's backend (artifacts.backends)."""

from __future__ import annotations

from ..artifacts.cache import Artifact
from .engine import CompiledEngine
from .vm import VMEngine

#: the engine class of each backend's name
ENGINES = {"compiled": CompiledEngine, "vm": VMEngine}


def make_engine(artifact: Artifact, *args, **kwargs):
    """The engine running ``artifact`` (arguments as CompiledEngine / VMEngine take them)."""
    return ENGINES[artifact.backend](artifact, *args, **kwargs)
