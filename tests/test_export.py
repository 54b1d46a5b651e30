"""chainsym export: the folder builds warning-free, its vectors check, names are stable."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from conftest import CHAINED4, PAPER, ROOT

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                              reason="gcc and make needed")
STRICT = "CFLAGS=-O2 -Wall -Wextra -Werror"


def _make(folder, *targets):
    return subprocess.run(["make", "-C", str(folder), "CC=gcc", STRICT, *targets],
                          capture_output=True, text=True, timeout=120)


def _export(spec, out):
    from chainsym.artifacts.export import export
    return export(spec, out)


@needs_cc
@pytest.mark.parametrize("which", ["paper", "chained4"])
def test_export_builds_warning_free_and_its_vectors_check(which, paper_spec, chained4_spec,
                                                          tmp_path):
    spec = paper_spec if which == "paper" else chained4_spec
    r = _export(spec, tmp_path / "exp")
    folder, name = r["folder"], r["name"]
    assert name == {"paper": "paper_unicycle", "chained4": "chained4"}[which]
    for f in (f"{name}_law.c", f"{name}_law.h", f"{name}_controller.h", "Makefile",
              "example.c", "vectors.txt", "README.md"):
        assert (folder / f).is_file(), f
    header = (folder / f"{name}_controller.h").read_text()
    for port in ("x", "beta", "e", "t", "gamma", "eps", "delta", "decay", "floor", "eta",
                 "beta_dot", "z", "chi", "Lambda"):
        assert f"double {port}[" in header
    assert "neighbour sum" in (folder / "README.md").read_text()
    m = _make(folder, "check")
    assert m.returncode == 0, m.stdout + m.stderr
    assert "warning" not in m.stderr
    assert f"{r['vectors']} vectors, 0 mismatches" in m.stdout
    assert (folder / f"lib{name}_law.a").is_file()
    # a wrong expected value is caught
    lines = (folder / "vectors.txt").read_text().splitlines()
    fields = lines[0].split()
    fields[-1] = float.hex(float.fromhex(fields[-1]) + 1e-9)
    (folder / "vectors.txt").write_text("\n".join([" ".join(fields)] + lines[1:]) + "\n")
    bad = subprocess.run(["./example", "vectors.txt"], cwd=folder, capture_output=True,
                         text=True, timeout=30)
    assert bad.returncode == 1 and "1 mismatches" in bad.stdout


@needs_cc
def test_export_names_do_not_follow_the_cache_key(chained4_spec, tmp_path):
    from chainsym.artifacts.keys import cache_key
    other = chained4_spec.with_values({"leader.velocities.v1": "0.25*cos(0.5*t)"})
    assert cache_key(other, "compiled", None, ()) != cache_key(chained4_spec, "compiled",
                                                                None, ())
    syms = []
    for k, spec in enumerate((chained4_spec, other)):
        r = _export(spec, tmp_path / f"e{k}")
        assert _make(r["folder"], "all").returncode == 0
        nm = subprocess.run(["nm", "-g", "--defined-only", str(r["folder"] / "libchained4_law.a")],
                            capture_output=True, text=True, check=True).stdout
        syms.append(sorted(ln.split()[-1] for ln in nm.splitlines() if len(ln.split()) == 3))
        assert sorted(p.name for p in r["folder"].iterdir() if p.suffix in (".c", ".h")) == \
            sorted(p.name for p in (tmp_path / "e0").iterdir() if p.suffix in (".c", ".h"))
    assert syms[0] == syms[1] and "chained4_law" in syms[0] and "chained4_eval" in syms[0]
    assert not any(s.startswith("cs") for s in syms[0])


def test_export_refuses_a_folder_it_did_not_write(tmp_path):
    mine = tmp_path / "project"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    r = subprocess.run([sys.executable, "-m", "chainsym", "export", str(CHAINED4), "--out",
                        str(mine)], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 5
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chainsym: output error:") and "fix:" in lines[0]
    assert sorted(p.name for p in mine.iterdir()) == ["notes.txt"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_export_replaces_its_own_folder(chained4_spec, tmp_path):
    out = tmp_path / "exp"
    _export(chained4_spec, out)
    (out / "stale.o").write_text("x")
    _export(chained4_spec, out)
    assert not (out / "stale.o").exists() and (out / ".chainsym-export").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp"]


def test_c_name():
    from chainsym.artifacts.export import c_name
    assert c_name("paper-unicycle") == "paper_unicycle"
    assert c_name("4wd robot") == "c_4wd_robot"
    assert c_name("int") == "c_int"
