"""chainsym export: the folder builds warning-free, its vectors check, names are stable."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import CHAINED4, PAPER, ROOT

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                              reason="gcc and make needed")
STRICT = "CFLAGS=-O2 -Wall -Wextra -Werror"


@pytest.fixture(autouse=True)
def _cache_root(gen_root, monkeypatch):
    """export builds through the pipeline: into the run's cache root, not generated/."""
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))


def _make(folder, *targets):
    return subprocess.run(["make", "-C", str(folder), "CC=gcc", STRICT, *targets],
                          capture_output=True, text=True, timeout=120)


def _export(spec, out, law="kinematic"):
    from chainsym.export import export
    return export(spec, out, law=law)


CAR = ROOT / "specs" / "car-like.yaml"


def _check(r):
    folder, name = r["folder"], r["name"]
    m = _make(folder, "check")
    assert m.returncode == 0, m.stdout + m.stderr
    assert "warning" not in m.stderr
    assert f"{r['vectors']} vectors, 0 mismatches" in m.stdout
    assert (folder / f"lib{name}.a").is_file()
    return folder, name


@needs_cc
@pytest.mark.parametrize("which, law", [
    ("paper", "adaptive"), pytest.param("paper", "robust", marks=pytest.mark.slow),
    pytest.param("chained4", "kinematic", marks=pytest.mark.slow)])
def test_export_builds_warning_free_and_its_vectors_check(which, law, paper_spec,
                                                          chained4_spec, tmp_path):
    spec = paper_spec if which == "paper" else chained4_spec
    r = _export(spec, tmp_path / "exp", law)
    name = r["name"]
    assert name == {"paper": "paper_unicycle", "chained4": "chained4"}[which]
    for f in (f"{name}_core.c", f"{name}_core.h", f"{name}_controller.h",
              f"{name}_controller.c", "Makefile", "check.c", "vectors.txt", "README.md"):
        assert (r["folder"] / f).is_file(), f
    header = (r["folder"] / f"{name}_controller.h").read_text()
    for port in (f"int {name}_step(", f"int {name}_message(", f"int {name}_message_dot(",
                 f"int {name}_agent(", "double xd[", "const double *zd;", "double w["):
        assert port in header, port
    if which == "paper":
        assert "N m" in header and "(X, Y, theta; the spec's units, m and rad)" in header
    folder, _ = _check(r)
    assert "neighbour" in (folder / "README.md").read_text()
    # a wrong expected value is caught
    lines = (folder / "vectors.txt").read_text().splitlines()
    fields = lines[0].split()
    fields[-1] = float.hex(float.fromhex(fields[-1]) + 1e-3)
    (folder / "vectors.txt").write_text("\n".join([" ".join(fields)] + lines[1:]) + "\n")
    bad = subprocess.run(["./check_vectors", "vectors.txt"], cwd=folder, capture_output=True,
                         text=True, timeout=30)
    assert bad.returncode == 1 and "1 mismatches" in bad.stdout


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("law", ["kinematic", "adaptive", "robust"])
def test_export_of_the_car_like_robot_checks(law, tmp_path):
    from chainsym.specfile import load_spec
    _check(_export(load_spec(CAR), tmp_path / "car", law))


@needs_cc
@pytest.mark.slow
def test_export_honours_input_limits_and_the_boundary_layer(paper_spec, tmp_path):
    """The exported step clips the torques as simulate's plant receives them and uses
    sat(s/phi): its vectors (the Controller's numbers) hold clipped torques."""
    spec = paper_spec.with_values({"model.input_limits": {"tau1": [-80, 80],
                                                          "tau2": [-60, 60]},
                                   "controller.boundary_layer": 5.0})
    r = _export(spec, tmp_path / "lim", "robust")
    folder, name = _check(r)
    header = (folder / f"{name}_controller.h").read_text()
    assert "after model.input_limits" in header and "tau_lim[4]" in header
    assert "boundary layer phi = 5" in (folder / "README.md").read_text()
    taus = []
    for line in (folder / "vectors.txt").read_text().splitlines():
        vals = line.split()
        nw = 1                                           # beta only (robust)
        taus.append([float.fromhex(v) for v in vals[-(2 + nw):-nw]])
    taus = np.array(taus)
    assert np.all(np.abs(taus[:, 0]) <= 80) and np.all(np.abs(taus[:, 1]) <= 60)
    assert np.any(np.isclose(np.abs(taus[:, 0]), 80)) or np.any(np.isclose(np.abs(taus[:, 1]), 60))


@pytest.mark.slow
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
        nm = subprocess.run(["nm", "-g", "--defined-only", str(r["folder"] / "libchained4.a")],
                            capture_output=True, text=True, check=True).stdout
        syms.append(sorted(ln.split()[-1] for ln in nm.splitlines() if len(ln.split()) == 3))
    assert syms[0] == syms[1] and "chained4_step" in syms[0] and "chained4_core" in syms[0]
    assert not any(s.startswith("cs") for s in syms[0])


def test_export_refuses_a_law_the_form_has_not(chained4_spec, tmp_path):
    from chainsym.errors import SpecError
    with pytest.raises(SpecError, match="--law"):
        _export(chained4_spec, tmp_path / "x", "adaptive")
    assert not list(tmp_path.iterdir())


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


@pytest.mark.slow
def test_export_replaces_its_own_folder(chained4_spec, tmp_path):
    out = tmp_path / "exp"
    _export(chained4_spec, out)
    (out / "stale.o").write_text("x")
    _export(chained4_spec, out)
    assert not (out / "stale.o").exists() and (out / ".chainsym-export").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["exp"]


def test_c_name():
    from chainsym.export import c_name
    assert c_name("paper-unicycle") == "paper_unicycle"
    assert c_name("4wd robot") == "c_4wd_robot"
    assert c_name("int") == "c_int"


def test_export_of_a_spec_without_dynamics_refuses_the_dynamic_laws(tmp_path, gen_root):
    """A kinematic-only form-A spec: --law adaptive is a one-line spec error (exit 2) naming
    --law and the missing model.dynamics, with nothing written."""
    from conftest import cli, cli_env, kinematic_only, one_line
    spec = tmp_path / "kin.yaml"
    spec.write_text(kinematic_only(PAPER.read_text()))
    env = cli_env(gen_root)
    for law in ("adaptive", "robust"):
        r = cli("export", spec, "--law", law, "--out", tmp_path / law, env=env)
        assert r.returncode == 2, r.stderr
        line = one_line(r.stderr)
        assert line.startswith(f"chainsym: spec error: --law: the {law} law needs the "
                               "robot's dynamics"), line
        assert "model.dynamics" in line and "(fix: use the kinematic law" in line
        assert not (tmp_path / law).exists()


@pytest.mark.slow
def test_export_of_a_spec_without_dynamics_exports_the_kinematic_law(tmp_path, gen_root):
    """The same kinematic-only spec exports its kinematic law (a build of its own)."""
    from conftest import cli, cli_env, kinematic_only
    spec = tmp_path / "kin.yaml"
    spec.write_text(kinematic_only(PAPER.read_text()))
    env = cli_env(gen_root)
    r = cli("export", spec, "--law", "kinematic", "--out", tmp_path / "kin", env=env)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "kin" / "paper_unicycle_controller.h").is_file()
    assert (tmp_path / "kin" / "vectors.txt").stat().st_size > 0
