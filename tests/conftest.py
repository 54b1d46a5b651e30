"""Shared test fixtures.

Generated artifacts go to one temporary cache root per test run (``gen_root``), shared by
the pytest-xdist workers of that run: chainsym's own file lock serialises concurrent builds
of one key, so a worker that asks for an artifact another worker is building waits and then
gets a cache hit. Nothing is ever written into the repository's generated/ folder. Tests
that tamper with an artifact must copy it into their own tmp_path first.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "specs" / "paper-unicycle.yaml"
CHAINED4 = ROOT / "specs" / "chained4.yaml"
SPEC_FILES = {"paper-unicycle": PAPER, "chained4": CHAINED4}

#: skip markers, decided once
needs_pdflatex = pytest.mark.skipif(shutil.which("pdflatex") is None,
                                    reason="pdflatex not installed (apt-get install texlive-latex-base)")
needs_make = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="gcc and make are needed")


#: parametrized cases kept out of make test's three minutes (whole functions carry
#: @pytest.mark.slow; these are single cases of functions whose other cases stay fast)
SLOW_CASES = {
    "tests/integration/test_cli.py::test_latex_has_the_laws_values_and_every_check[spec1]",
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.nodeid in SLOW_CASES:
            item.add_marker(pytest.mark.slow)


# ---- the command line ------------------------------------------------------------------
def cli_env(gen_root: Path | None = None, **extra) -> dict:
    """The environment of a ``python -m chainsym`` subprocess: this checkout first on
    PYTHONPATH and, with ``gen_root``, its cache root."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    if gen_root is not None:
        env["CHAINSYM_GENERATED"] = str(gen_root)
    env.update(extra)
    return env


def cli(*args, env: dict | None = None, cwd: Path = ROOT, timeout: float = 600, **kw):
    """``python -m chainsym ARGS`` in a subprocess (text output captured)."""
    return subprocess.run([sys.executable, "-m", "chainsym", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout,
                          **kw)


def one_line(stderr: str, warnings_ok: bool = False) -> str:
    """The one line a failing command prints (no traceback; ``warnings_ok``: lines that
    start with 'warning:' are not counted)."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.strip().splitlines()
             if not (warnings_ok and ln.startswith("warning:"))]
    assert len(lines) == 1, f"expected one line on stderr, got {stderr!r}"
    return lines[0]


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes): a snapshot to compare."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def run_cache_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The run-wide temporary cache root (the same folder in every xdist worker)."""
    root = run_dir(tmp_path_factory) / "chainsym-generated"
    root.mkdir(parents=True, exist_ok=True)
    return root


@pytest.fixture(scope="session")
def gen_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return run_cache_root(tmp_path_factory)


@pytest.fixture(scope="session")
def cache_root(gen_root: Path) -> Path:
    """The same run-wide cache root as ``gen_root`` (the name the artifact tests use)."""
    return gen_root


# ---- synthetic results (plots and outputs without a run) ------------------------------
def synthetic(m: int, n: int, form: str, law: str, N: int = 40, p: int = 2,
              seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 2.0, N)
    xd = np.stack([np.sin(t * (i + 1)) for i in range(n)], axis=1)
    decay = np.exp(-2.0 * t)[:, None, None]
    x0 = rng.normal(size=(1, m, n))
    x = xd[:, None, :] + decay * x0 + 0.01 * np.cos(t)[:, None, None]
    z = xd[:, None, :] + decay * x0
    z[-1, 0, :] = xd[-1]                      # an exact zero error: must not break the log axis
    data = {"t": t, "x": x, "xd": xd, "z": z,
            "beta": rng.normal(size=(N, m, n - 2)),
            "eta": rng.normal(size=(N, m, 2))}
    if form == "A":
        data["q"] = x + 0.1
        data["qd"] = xd + 0.1
    if law != "kinematic":
        data["u"] = rng.normal(size=(N, m, 2))
        data["tau"] = rng.normal(size=(N, m, 2))
        data["a_hat"] = 1.0 + 0.1 * rng.normal(size=(N, m, p))
    return data


def names(m: int) -> list[str]:
    return [f"r{j + 1}" for j in range(m)]


# ---- one artifact per spec and backend per run, shared by the xdist workers -------------
# Under xdist a worker warms everything in its own order (gw0 from the front, gw1 from the
# back), so the two meet in the middle instead of building the same entries.
ARTIFACTS = [(s, b) for s in SPEC_FILES for b in ("compiled", "vm")]


class Memo:
    """A memoised function of hashable keys; ``warm`` keys are made first under xdist."""

    def __init__(self, fn, warm=()):
        self.fn, self.values, self.warm = fn, {}, list(warm)

    def __call__(self, *key):
        if self.warm and os.environ.get("PYTEST_XDIST_WORKER"):
            warm, self.warm = worker_order(self.warm), []
            for k in warm:
                self(*k)
        if key not in self.values:
            self.values[key] = self.fn(*key)
        return self.values[key]


def worker_order(items: list) -> list:
    w = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return items[::-1] if w[2:].isdigit() and int(w[2:]) % 2 else items


def run_dir(tmp_path_factory) -> Path:
    """The run-wide temporary folder (shared by the xdist workers)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def specs():
    """specs(name) -> the loaded bundled spec ``name`` (paper-unicycle, chained4)."""
    from chainsym.specfile import load_spec
    return Memo(lambda name: load_spec(SPEC_FILES[name]))


@pytest.fixture(scope="session")
def artifact(specs, gen_root):
    """artifact(name, backend) -> the bundled spec's artifact under the run's cache root."""
    from chainsym.artifacts.cache import generate
    return Memo(lambda name, backend: generate(specs(name), backend=backend, root=gen_root),
                warm=ARTIFACTS)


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


def kinematic_only(text: str) -> str:
    """The paper spec without model.dynamics (and what only the dynamic laws read)."""
    out, skip = [], False
    for line in text.splitlines():
        if line.startswith("  dynamics:"):
            skip = True
            continue
        if skip and line.startswith("    "):
            continue
        skip = False
        if line.strip().startswith(("inertia_parameters", "K:", "Gamma:", "a_hat0:", "a_bar:",
                                    "gamma_a:")):
            continue
        out.append(line)
    return "\n".join(out) + "\n"


# ---- results folders -------------------------------------------------------------------
def complete_results(out: Path) -> dict:
    """Assert ``out`` is a complete results folder chainsym wrote (its marker, exactly the
    files its summary lists, a finite trajectory reaching the summary's t); its summary."""
    import json

    from chainsym.report import results
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True
    assert sorted(summary["files"]) == sorted(p.name for p in out.iterdir())
    assert (out / results.MARKER).is_file()
    with np.load(out / "trajectory.npz") as data:
        assert data["t"].size >= 2 and np.all(np.isfinite(data["x"]))
        assert data["t"][-1] == pytest.approx(summary["t_reached"])
    return summary


@pytest.fixture
def work(gen_root, paper_spec, build, monkeypatch, tmp_path):
    """The paper spec's artifact is built; the CLI runs in-process in tmp_path."""
    build(paper_spec)
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    monkeypatch.chdir(tmp_path)
    return tmp_path
