"""What an installed (non-editable) chainsym needs: every non-Python file the package reads at
run time is package data in pyproject.toml, only chainsym's own packages ship, and the code
fingerprint in the cache key covers every shipped source that shapes an artifact.

The end-to-end check (build a wheel, install it into a fresh venv, generate and simulate from
an empty folder) is `make wheel-check` (.ci/wheel-check), run by .ci/run."""

from __future__ import annotations

import fnmatch
import shutil
from pathlib import Path

import pytest

from conftest import ROOT

PKG = ROOT / "chainsym"
FINGERPRINTED = ("model", "derivation", "codegen", "codegen/c", "artifacts")

try:
    import tomllib
except ModuleNotFoundError:          # Python 3.10
    tomllib = pytest.importorskip("tomli")


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _package_data() -> list[str]:
    return _pyproject()["tool"]["setuptools"]["package-data"]["chainsym"]


def _data_files() -> list[str]:
    """Every file under chainsym/ that is not Python source or bytecode, relative to it."""
    return sorted(str(f.relative_to(PKG)) for f in PKG.rglob("*")
                  if f.is_file() and "__pycache__" not in f.parts
                  and f.suffix not in (".py", ".pyc"))


def test_package_data_covers_every_non_python_file():
    files = _data_files()
    assert "codegen/c/driver.c" in files and "codegen/c/kernel_common.h" in files
    patterns = _package_data()
    missing = [f for f in files if not any(fnmatch.fnmatch(f, p) for p in patterns)]
    assert not missing, f"not in [tool.setuptools.package-data] of pyproject.toml: {missing}"


def test_every_package_data_pattern_matches_a_file():
    files = _data_files()
    for p in _package_data():
        assert any(fnmatch.fnmatch(f, p) for f in files), f"package-data '{p}' matches nothing"


def test_files_the_build_copies_are_package_data():
    """artifacts.build copies the driver and the header the kernels include into every
    compiled artifact: both must exist under the package and be shipped."""
    from chainsym.artifacts import names
    patterns = _package_data()
    for f in (names.DRIVER, names.KERNEL_COMMON):
        assert f.is_file(), f
        rel = str(f.relative_to(PKG.resolve()))
        assert any(fnmatch.fnmatch(rel, p) for p in patterns), rel


def test_only_chainsym_packages_ship():
    """tests/, benchmarks/ and the other top-level folders are never packaged."""
    setuptools = pytest.importorskip("setuptools")
    find = _pyproject()["tool"]["setuptools"]["packages"]["find"]
    pkgs = setuptools.find_packages(where=str(ROOT), include=find["include"],
                                    exclude=find.get("exclude", ()))
    assert "chainsym" in pkgs
    assert all(p == "chainsym" or p.startswith("chainsym.") for p in pkgs), pkgs
    # every folder with Python code under chainsym/ is a package (else its modules would not
    # ship with the find include above)
    for d in PKG.rglob("*"):
        if d.is_dir() and d.name != "__pycache__" and any(d.glob("*.py")):
            assert (d / "__init__.py").is_file(), f"{d.relative_to(ROOT)} has no __init__.py"


@pytest.fixture
def pkg_copy(tmp_path, monkeypatch):
    """chainsym/ copied to tmp_path, with keys.code_fingerprint reading the copy."""
    from chainsym.artifacts import keys
    copy = tmp_path / "chainsym"
    shutil.copytree(PKG, copy, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    monkeypatch.setattr(keys, "__file__", str(copy / "artifacts" / "keys.py"))
    return copy


def test_fingerprint_ignores_bytecode_and_other_files(pkg_copy, monkeypatch):
    from chainsym.artifacts import keys
    fp = keys.code_fingerprint()
    cache_dir = pkg_copy / "codegen" / "c" / "__pycache__"
    cache_dir.mkdir()
    (cache_dir / "x.cpython-311.pyc").write_bytes(b"\0")
    (pkg_copy / "codegen" / "notes.txt").write_text("not code")
    assert keys.code_fingerprint() == fp
    # it hashes names and contents, not paths: the copy's is the checkout's
    monkeypatch.setattr(keys, "__file__", str(PKG / "artifacts" / "keys.py"))
    assert keys.code_fingerprint() == fp


def test_fingerprint_changes_with_the_kernel_header(pkg_copy):
    from chainsym.artifacts import keys
    before = keys.code_fingerprint()
    h = pkg_copy / "codegen" / "c" / "kernel_common.h"
    h.write_text(h.read_text() + "\n/* changed */\n")
    assert keys.code_fingerprint() != before


def test_fingerprint_covers_every_shipped_source(pkg_copy):
    """Each .py, .c and .h file of the packages that shape an artifact changes the hash."""
    from chainsym.artifacts import keys
    base = keys.code_fingerprint()
    covered = []
    for sub in FINGERPRINTED:
        for f in sorted((pkg_copy / sub).iterdir()):
            if not f.is_file() or f.suffix not in (".py", ".c", ".h"):
                continue
            original = f.read_bytes()
            f.write_bytes(original + b"\n")
            assert keys.code_fingerprint() != base, f"{f.relative_to(pkg_copy)} not hashed"
            f.write_bytes(original)
            covered.append(f.suffix)
    assert {".py", ".c", ".h"} <= set(covered)
    assert keys.code_fingerprint() == base
