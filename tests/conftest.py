"""Shared test fixtures.

Generated artifacts go to one temporary cache root per test run (``gen_root``), shared by
the pytest-xdist workers of that run: chainsym's own file lock serialises concurrent builds
of one key, so a worker that asks for an artifact another worker is building waits and then
gets a cache hit. Nothing is ever written into the repository's generated/ folder. Tests
that tamper with an artifact must copy it into their own tmp_path first.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "specs" / "paper-unicycle.yaml"
CHAINED4 = ROOT / "specs" / "chained4.yaml"


def run_cache_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run-wide temporary cache root (the same folder in every xdist worker)."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        base = base.parent            # the run's folder, parent of every popen-gwN
    root = base / "chainsym-generated"
    root.mkdir(parents=True, exist_ok=True)
    return root


@pytest.fixture(scope="session")
def gen_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return run_cache_root(tmp_path_factory)


@pytest.fixture(scope="session")
def paper_spec():
    from chainsym.specfile import load_spec
    return load_spec(PAPER)


@pytest.fixture(scope="session")
def chained4_spec():
    from chainsym.specfile import load_spec
    return load_spec(CHAINED4)


@pytest.fixture(scope="session")
def build(gen_root):
    """build(spec, backend="compiled") -> Artifact, cached under gen_root."""
    from chainsym.artifacts.cache import generate

    def _build(spec, backend: str = "compiled"):
        return generate(spec, backend=backend, root=gen_root)
    return _build
