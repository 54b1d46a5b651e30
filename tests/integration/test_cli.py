"""The issue-level commands on the bundled specs: check, show, latex, generate."""

from __future__ import annotations

import json
import shutil

import pytest
import sympy as sp

from conftest import CHAINED4, PAPER, ROOT
from conftest import cli as _cli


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


def _parse(text):
    """The str form of chainsym show --format json, parsed with the spec's names as real
    symbols (I, beta, ... would otherwise be SymPy's own)."""
    names = ("I", "L", "P", "R", "X", "Y", "m", "theta", "eps", "beta1", "x1", "x2", "x3",
             "xi1", "xi2", "dxi1", "dxi2", "dx3", "y1", "y2", "y3", "t")
    return sp.sympify(text, locals={n: sp.Symbol(n, real=True) for n in names})


def test_show_json_gives_the_corrected_B_tilde():
    r = _cli("show", str(PAPER), "B_tilde", "--format", "json")
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert list(data) == ["B_tilde"]
    assert "Symbol(" not in data["B_tilde"]                  # str form, not srepr
    B = _parse(data["B_tilde"])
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
        _parse(data[name])
    # chained quantities are written in chained coordinates, not in q
    for name in ("T", "M_tilde", "C_tilde", "B_tilde", "Y", "chi"):
        free = {str(s) for s in _parse(data[name]).free_symbols}
        assert not free & {"X", "Y", "theta"}, (name, free)


@pytest.mark.slow
def test_show_json_srepr_flag_and_misuse():
    r = _cli("show", str(CHAINED4), "f", "--format", "json", "--srepr")
    assert r.returncode == 0, r.stderr
    text = json.loads(r.stdout)["f"]
    assert text.startswith("ImmutableDenseMatrix(") and "Symbol(" in text
    plain = json.loads(_cli("show", str(CHAINED4), "f", "--format", "json").stdout)["f"]
    assert sp.sympify(text) == sp.ImmutableMatrix(sp.sympify(plain).subs(
        {s: sp.Symbol(str(s), real=True) for s in sp.sympify(plain).free_symbols}))
    r = _cli("show", str(CHAINED4), "f", "--srepr")
    assert r.returncode == 2 and r.stderr.startswith("chainsym: spec error: --srepr")


def test_debug_after_the_subcommand_and_help_shows_defaults():
    r = _cli("check", "no-such.yaml", "--debug")
    assert r.returncode == 2 and "Traceback" in r.stderr
    r = _cli("check", "no-such.yaml")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    r = _cli("simulate", "--help")
    assert r.returncode == 0
    assert "(default: compiled)" in r.stdout and "examples:" in r.stdout
    import argparse

    from chainsym.cli import build_parser
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        assert parser.epilog and "examples:" in parser.epilog, name
        for action in parser._actions:
            assert action.help, (name, action.dest)          # every option has a help text


@pytest.mark.parametrize("args, expect", [
    (["--t-final", "-1"], "--t-final: must be a positive number, got -1.0 (fix: give e.g. "
                          "--t-final 20)"),
    (["--dt", "0.007"], "does not divide t_final = 20 s"),
    (["--t-final", "5.0005"], "fix: give a --t-final that is a multiple of dt")])
def test_run_length_errors(args, expect, tmp_path):
    import os
    env = dict(os.environ, CHAINSYM_GENERATED=str(tmp_path / "gen"))
    r = _cli("simulate", str(PAPER), *args, "--out", str(tmp_path / "res"), env=env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and expect in lines[0], r.stderr
    assert not (tmp_path / "res").exists() and not (tmp_path / "gen").exists()


def test_spec_dt_must_divide_t_final():
    from chainsym.errors import SpecError
    from chainsym.pipeline import load_spec
    text = PAPER.read_text().replace("dt: 1.0e-3", "dt: 0.007")
    with pytest.raises(SpecError, match="does not divide"):
        load_spec(text)


@pytest.mark.slow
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


@pytest.mark.parametrize("spec", [PAPER, CHAINED4])
def test_latex_has_the_laws_values_and_every_check(spec, tmp_path):
    from chainsym.report.latex import PAPER_TITLE, prose
    tex = tmp_path / "r.tex"
    r = _cli("latex", str(spec), "-o", str(tex), *(["--pdf"] if shutil.which("pdflatex")
                                                     else []))
    assert r.returncode == 0, r.stdout + r.stderr
    text = tex.read_text()
    assert PAPER_TITLE in text
    assert "\\begin{document}" in text and "errat" in text.lower()
    for section in ("The control laws", "Parameter values", "Agents", "Communication graph"):
        assert "\\section{" + section + "}" in text
    assert "\\varepsilon" in text and "e_j &= \\sum_i a_{ji}" in text
    assert "(0.3,)" not in text and "B~" not in text and "T^T" not in text
    check = _cli("check", str(spec)).stdout.splitlines()
    rows = check[check.index(next(ln for ln in check if ln.startswith("-----"))) + 1:-1]
    assert rows
    for row in rows:                                    # every row chainsym check prints
        name = row.split("  ")[0].strip()
        assert prose(name) in text, name
    if spec == PAPER:
        assert "\\subsection*{Adaptive law}" in text and "\\subsection*{Robust law}" in text
        assert "\\tilde B^{-1}" in text and "r1 & r2 & 1" in text
        assert "K$ & (50, 50)" in text
    else:
        assert "do not apply" in text
    if shutil.which("pdflatex"):
        assert (tmp_path / "r.pdf").stat().st_size > 10_000


def test_nice_step_divides():
    from chainsym.model.limits import nice_step, step_remainder
    for t_final, dt_max in ((2.0, 1.24e-3), (20.0, 7e-3), (1.7, 3e-3), (30.0, 0.0123)):
        v = nice_step(t_final, dt_max)
        assert 0 < v <= dt_max and step_remainder(t_final, v) is None, (t_final, dt_max, v)
    assert nice_step(2.0, 1.24e-3) == 1e-3 and nice_step(20.0, 7e-3) == 5e-3
