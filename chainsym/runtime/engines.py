"""The engine of an artifact: the compiled driver or CasADi's interpreter, chosen by the
artifact's backend (artifacts.backends)."""

from __future__ import annotations

from ..artifacts.cache import Artifact
from .engine import CompiledEngine
from .vm import VMEngine

#: the engine class of each backend's name
ENGINES = {"compiled": CompiledEngine, "vm": VMEngine}


def make_engine(artifact: Artifact, *args, domain=(), **kwargs):
    """The engine running ``artifact`` (arguments as CompiledEngine / VMEngine take them);
    ``domain`` (abi.domain_checks) goes to the engine that tests it itself (the compiled
    kernels hold their own)."""
    engine = ENGINES[artifact.backend]
    if engine.tests_domain:
        kwargs["domain"] = domain
    return engine(artifact, *args, **kwargs)
