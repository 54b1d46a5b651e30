"""The issue-level commands on the bundled specs: check, show, latex, generate."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
import sympy as sp

from conftest import CHAINED4, PAPER, ROOT


def _cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "chainsym", *args], capture_output=True,
                          text=True, cwd=ROOT, env=env, timeout=300)


@pytest.mark.parametrize("spec, expect", [(PAPER, ["chained form", "Property 1",
                                                   "Property 2", "B~, M~ invertible",
                                                   "transversality eps=[0.3]"]),
                                          (CHAINED4, ["transversality eps=[0.15, 0.3]"])])
def test_check_passes_and_prints_figures(spec, expect):
    r = _cli("check", str(spec))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "all checks pass" in r.stdout
    for name in expect + ["z' = chi [v, -beta']", "every agent reachable"]:
        assert name in r.stdout
    assert "min |det G| =" in r.stdout


def test_show_json_gives_the_corrected_B_tilde():
    r = _cli("show", str(PAPER), "B_tilde", "--format", "json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert list(data) == ["B_tilde"]
    B = sp.sympify(data["B_tilde"])
    x3, L, R = (sp.Symbol(s, real=True) for s in ("x3", "L", "R"))
    assert sp.simplify(sp.Matrix(B) - sp.Matrix([[x3 - L, x3 + L], [1, 1]]) / R) == sp.zeros(2, 2)


def test_show_all_quantities_roundtrip():
    r = _cli("show", str(PAPER), "--format", "json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    for name in ("chained_state", "input_map", "T", "phi", "group_product", "group_inverse",
                 "dl", "dr", "f", "df_dbeta", "G", "G_inv", "M_z", "chi", "M_tilde",
                 "C_tilde", "G_tilde", "B_tilde", "Y", "inertia_parameters"):
        assert name in data
        sp.sympify(data[name])
    # chained quantities are written in chained coordinates, not in q
    for name in ("T", "M_tilde", "C_tilde", "B_tilde", "Y", "chi"):
        free = {str(s) for s in sp.sympify(data[name]).free_symbols}
        assert not free & {"X", "Y", "theta"}, (name, free)


@pytest.mark.skipif(shutil.which("pdflatex") is None, reason="pdflatex not installed")
def test_latex_pdf(tmp_path):
    tex = tmp_path / "paper.tex"
    r = _cli("latex", str(PAPER), "-o", str(tex), "--pdf")
    assert r.returncode == 0, r.stdout + r.stderr
    assert tex.is_file() and (tmp_path / "paper.pdf").stat().st_size > 10_000
    text = tex.read_text()
    assert "\\begin{document}" in text and "errat" in text.lower()


def test_generate_fast_math_and_its_misuse(gen_root, tmp_path):
    import os
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen_root))
    r = _cli("generate", str(CHAINED4), "--fast-math", env=env)
    assert r.returncode == 0, r.stderr
    path = next(ln.split()[1] for ln in r.stdout.splitlines() if ln.startswith("artifact"))
    man = json.loads((ROOT / path / "manifest.json").read_text())
    assert "-ffast-math" in man["flags"] and man["kernels"]["kinematic"]["run"]
    empty = tmp_path / "gen"
    for cmd in (["generate", str(CHAINED4)],
                ["simulate", str(CHAINED4), "--out", str(tmp_path / "res")]):
        r = _cli(*cmd, "--fast-math", "--backend", "vm",
                 env=dict(os.environ, CHAINSYM_GENERATED=str(empty)))
        assert r.returncode == 4
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "--fast-math" in lines[0] and "fix:" in lines[0]
        assert not empty.exists() and not (tmp_path / "res").exists()


@pytest.mark.parametrize("value", ["0", "-2", "two", "1.5"])
def test_bad_threads_is_one_line_before_anything_is_built(value, tmp_path):
    import os
    gen = tmp_path / "gen"
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen))
    r = _cli("simulate", str(PAPER), "--threads", value, "--out", str(tmp_path / "res"),
             env=env)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("chainsym: spec error: --threads")
    assert "fix:" in lines[0] and "Traceback" not in r.stderr
    assert not gen.exists() and not (tmp_path / "res").exists()
