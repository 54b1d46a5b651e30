"""Tests of chainsym.report: PNG plots, `chainsym show` rendering and the LaTeX report.

All data here is synthetic (no derivation, no simulation), so the module runs in seconds.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import sympy as sp

from chainsym.errors import OutputError, SpecError
from chainsym.report.latex import compile_pdf, escape_text, latex_document
from chainsym.report.plots import MAX_AGENTS, make_figures, select_agents, write_plots
from chainsym.report.show import QUANTITIES, render
from conftest import names, synthetic
from conftest import needs_pdflatex

ROOT = Path(__file__).resolve().parents[2]
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


# --- synthetic results -----------------------------------------------------------------------

def assert_pngs(paths: list[Path], expected: list[str], out: Path) -> None:
    assert [p.name for p in paths] == expected
    for p in paths:
        assert p.parent == out and p.is_file() and p.stat().st_size > 1000
        assert p.read_bytes()[:8] == PNG_SIGNATURE
    assert not [f for f in os.listdir(out) if f.endswith(".tmp")], "temporary files left"


# --- plots -------------------------------------------------------------------------------------

def test_plots_form_a_kinematic(tmp_path: Path) -> None:
    out = tmp_path / "results" / "kinematic"
    paths = write_plots(synthetic(3, 3, "A", "kinematic"), (), out, names(3), "kinematic", "A")
    assert_pngs(paths, ["chained_x1.png", "chained_x2.png", "chained_x3.png", "paths.png",
                        "errors.png", "inputs.png"], out)


def test_plots_form_a_adaptive(tmp_path: Path) -> None:
    data = synthetic(5, 3, "A", "adaptive")
    paths = write_plots(data, ["m", "I"], tmp_path, names(5),
                        "adaptive", "A")
    assert_pngs(paths, ["chained_x1.png", "chained_x2.png", "chained_x3.png", "paths.png",
                        "errors.png", "inputs.png", "parameters.png"], tmp_path)
    figs = make_figures(data, ["m", "I"], names(5), "adaptive", "A")
    assert "tau" in figs["inputs.png"].axes[0].get_title()
    assert r"$\hat a$: $m$" == figs["parameters.png"].axes[0].get_ylabel()


def test_plots_form_b_n4(tmp_path: Path) -> None:
    data = synthetic(4, 4, "B", "kinematic")
    paths = write_plots(data, (), tmp_path, names(4), "kinematic", "B")
    assert_pngs(paths, [f"chained_x{i}.png" for i in range(1, 5)]
                + ["paths.png", "errors.png", "inputs.png"], tmp_path)
    fig = make_figures(data, (), names(4), "kinematic", "B")["chained_x1.png"]
    ax = fig.axes[0]
    assert ax.get_title() == ("chained state $x_{1}$ of every agent and the leader's "
                              "$x_{d,1}$ (kinematic law)")
    assert len(ax.get_lines()) == 4 + 1
    leader = ax.get_lines()[-1]
    assert leader.get_linestyle() == "--" and leader.get_color() == "black"
    assert leader.get_linewidth() > ax.get_lines()[0].get_linewidth()


def test_plots_large_team_draws_at_most_50(tmp_path: Path) -> None:
    m = 200
    data = synthetic(m, 3, "A", "kinematic", N=20)
    figs = make_figures(data, (), names(m), "kinematic", "A")
    ax = figs["chained_x2.png"].axes[0]
    assert len(ax.get_lines()) == MAX_AGENTS + 1
    assert "50 of 200 agents (evenly chosen)" in ax.get_title()
    for name in ("paths.png", "errors.png", "inputs.png"):
        assert "50 of 200 agents" in figs[name].axes[0].get_title()
    # errors: 50 agents plus the max over all 200
    assert len(figs["errors.png"].axes[0].get_lines()) == MAX_AGENTS + 1
    paths = write_plots(data, (), tmp_path, names(m), "kinematic", "A")
    assert len(paths) == 6
    idx = select_agents(m)
    assert len(idx) == 50 and idx[0] == 0 and idx[-1] == m - 1 and len(set(idx)) == 50
    assert list(select_agents(7)) == list(range(7))


def test_plots_reject_bad_input(tmp_path: Path) -> None:
    data = synthetic(3, 3, "A", "kinematic")
    with pytest.raises(OutputError, match="agent names"):
        write_plots(data, (), tmp_path, names(2), "kinematic", "A")
    with pytest.raises(OutputError, match="'tau'"):
        write_plots(data, (), tmp_path, names(3), "adaptive", "A")
    del data["q"]
    with pytest.raises(OutputError, match="'q'"):
        write_plots(data, (), tmp_path, names(3), "kinematic", "A")


@pytest.mark.slow
def test_plots_do_not_touch_pyplot() -> None:
    code = ("import sys, tempfile, pathlib\n"
            "sys.path.insert(0, 'tests')\n"
            "from conftest import synthetic\n"
            "from chainsym.report.plots import write_plots\n"
            "d = tempfile.mkdtemp()\n"
            "write_plots(synthetic(2, 3, 'B', 'kinematic'), (), pathlib.Path(d), ['a', 'b'],"
            " 'kinematic', 'B')\n"
            "assert 'matplotlib.pyplot' not in sys.modules\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


# --- show --------------------------------------------------------------------------------------

def quantities() -> dict[str, object]:
    x1, x2, x3, R, L = sp.symbols("x1 x2 x3 R L", real=True)
    b = sp.Symbol("beta1", real=True)
    e = sp.Symbol("eps", positive=True)
    return {
        "phi": sp.ImmutableMatrix([0, 0, -sp.Rational(1, 5) * sp.sin(sp.Symbol("t"))]),
        "f": sp.ImmutableMatrix([e * sp.sin(b), e * sp.cos(b), e**2 / 4 * sp.sin(2 * b)]),
        "G": sp.ImmutableMatrix([[1, 0, e * sp.cos(b)], [0, 1, -e * sp.sin(b)],
                                 [e * sp.cos(b), 0, e**2 / 2 * sp.cos(2 * b)]]),
        "B_tilde": sp.ImmutableMatrix([[x3 - L, x3 + L], [1, 1]]) / R,
        "inertia_parameters": sp.ImmutableMatrix(sp.symbols("m I", positive=True)),
        "chained_state": sp.ImmutableMatrix([-x1, x2, x3]),
    }


def test_show_json_roundtrip() -> None:
    q = quantities()
    out = json.loads(render(q, None, "json"))
    assert set(out) == set(q)
    for name, text in out.items():
        assert "Symbol(" not in text, name                  # SymPy's str form
        names = {str(s): s for s in sp.ImmutableMatrix(q[name]).free_symbols}
        assert sp.ImmutableMatrix(sp.sympify(text, locals=names)) == q[name], name
    assert out["B_tilde"] == "Matrix([[(-L + x3)/R, (L + x3)/R], [1/R, 1/R]])"
    # --srepr: the rebuilt symbols keep their assumptions (real=True), not just their names
    exact = json.loads(render(q, None, "json", srepr=True))
    for name, text in exact.items():
        assert sp.sympify(text) == q[name], name
    rebuilt = sp.sympify(exact["B_tilde"])
    assert all(s.is_real for s in rebuilt.free_symbols)


def test_show_text_and_latex() -> None:
    q = quantities()
    text = render(q, ["G", "f"], "text")
    assert text.index("G:") < text.index("f:")
    assert "phi" not in text
    lines = render(q, ["B_tilde", "G"], "latex").strip().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("B_tilde = \\[") and lines[0].endswith("\\]")
    assert "\\begin{array}" in lines[0]
    # every name, in the canonical order, when names is None
    assert [ln.split(" = ")[0] for ln in render(q, None, "latex").splitlines()] == \
        [n for n in QUANTITIES if n in q]


def test_show_unknown_name_did_you_mean() -> None:
    with pytest.raises(SpecError) as info:
        render(quantities(), ["B_tilda"], "text")
    err = info.value
    assert err.path == "show.quantity" and "unknown quantity 'B_tilda'" in err.message
    assert "B_tilde" in err.hint and "did you mean" in err.hint
    with pytest.raises(SpecError) as info:
        render(quantities(), ["zzzzzz"], "text")
    assert "known quantities" in info.value.hint and "M_tilde" in info.value.hint


def test_show_known_but_absent() -> None:
    form_b = {k: v for k, v in quantities().items()
              if k not in ("B_tilde", "inertia_parameters", "chained_state")}
    with pytest.raises(SpecError, match="form B") as info:
        render(form_b, ["M_tilde"], "text")
    assert "no dynamics" in info.value.hint
    with pytest.raises(SpecError) as info:
        render(form_b, ["G_inv"], "json")
    assert "numerically" in info.value.hint and "n > 3" in info.value.hint
    with pytest.raises(SpecError, match="unknown format"):
        render(form_b, None, "yaml")


# --- LaTeX -------------------------------------------------------------------------------------

def report_quantities() -> dict[str, object]:
    q = quantities()
    x3, th, ph, ps = sp.symbols("x3 theta phi psi", real=True)
    c, s = sp.cos, sp.sin
    q["T"] = sp.ImmutableMatrix([[x3, 1], [-1, 0]])
    rx = sp.Matrix([[1, 0, 0], [0, c(ph), -s(ph)], [0, s(ph), c(ph)]])
    ry = sp.Matrix([[c(th), 0, s(th)], [0, 1, 0], [-s(th), 0, c(th)]])
    rz = sp.Matrix([[c(ps), -s(ps), 0], [s(ps), c(ps), 0], [0, 0, 1]])
    q["chi"] = sp.ImmutableMatrix(rz * ry * rx)      # a 3x3 trigonometric (rotation) matrix
    # a long entry, forcing the entry-by-entry layout
    q["Y"] = sp.ImmutableMatrix([[sum(sp.Symbol(f"x{i}") ** i * c(th * i) for i in range(1, 25)),
                                  0]])
    q["custom_thing"] = sp.Symbol("k_1") + 1
    return q


def report(q: dict[str, object]) -> str:
    summary = {"name": "paper-unicycle", "form": "A", "n": 3, "agents": 5,
               "law": "adaptive", "eps": [0.5], "graph": {"kind": "ring", "edges": 5},
               "description": "50% of #1 & r_2's {test} ~ $x^2$ \\ <a> | [opt] caf\u00e9 \u03b2"}
    checks = [("Property 1: dM~/dt - 2 C~ skew", True, "eq. (22)", "max |.| = 1e-15"),
              ("transversality_min_det", False, "Lemma 1", "[min] |det G| = 0 < 1e-9 & 50%")]
    errata = ["B~ = (1/R)[[x3 - L, x3 + L], [1, 1]]; the report prints "
              "[[x3 + L, x3 - L], [1, 1]].",
              "eq. (13) prints '- Delta'; the proof (16) and eq. (44) need '+ Delta' (used here)."]
    return latex_document("Derivation of paper_unicycle #1", summary, q, checks, errata)


def test_latex_document_contents() -> None:
    q = report_quantities()
    doc = report(q)
    assert doc.count("\\begin{document}") == 1 and doc.rstrip().endswith("\\end{document}")
    for name in q:
        assert "\\texttt{" + escape_text(name) + "}" in doc, name
    for section in ("Inputs", "Derived quantities", "Checks", "Report errata that apply"):
        assert "\\section{" + section + "}" in doc
    assert "\\textbf{FAIL}" in doc and "pass" in doc
    assert "bmatrix" not in doc and "\\date{}" in doc
    assert "\\texttt{paper\\_unicycle}" not in doc and "paper\\_unicycle \\#1" in doc
    assert "caf" in doc and "\u00e9" not in doc and "\u03b2" not in doc   # ASCII only
    assert doc.isascii()
    assert "A 1 by 2 matrix, shown entry by entry" in doc
    assert report(q) == doc                      # deterministic, no timestamp


def test_escape_text() -> None:
    assert escape_text("a_b#c%d&e$f") == r"a\_b\#c\%d\&e\$f"
    assert escape_text("{x}~^\\") == r"\{x\}\textasciitilde{}\textasciicircum{}\textbackslash{}"
    assert escape_text("[1]") == "{[}1{]}"


def test_compile_pdf_absent(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(shutil, "which", lambda name: None)
    tex = tmp_path / "r.tex"
    tex.write_text(report(quantities()))
    assert compile_pdf(tex) is None
    assert not tex.with_suffix(".pdf").exists()


@needs_pdflatex
def test_compile_pdf(tmp_path: Path) -> None:
    tex = tmp_path / "report.tex"
    tex.write_text(report(report_quantities()))
    pdf = compile_pdf(tex)
    assert pdf == tmp_path / "report.pdf"
    assert pdf.is_file() and pdf.read_bytes()[:5] == b"%PDF-"
    assert sorted(os.listdir(tmp_path)) == ["report.pdf", "report.tex"]   # nothing else left


@needs_pdflatex
def test_compile_pdf_failure(tmp_path: Path) -> None:
    tex = tmp_path / "bad.tex"
    tex.write_text("\\documentclass{article}\\begin{document}\\undefinedmacro\\end{document}\n")
    with pytest.raises(OutputError, match="Undefined control sequence") as info:
        compile_pdf(tex)
    assert "pdflatex failed" in info.value.message
    assert not tex.with_suffix(".pdf").exists()


def test_readme_lists_every_quantity_of_show():
    """The README's list of `show` quantities is the one list (derivation/quantities.py)."""
    import re
    from chainsym.derivation.quantities import QUANTITIES as ALL
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    block = text.split("Quantities for `show`:", 1)[1].split(".\n", 1)[0]
    assert re.findall(r"\w+", block) == list(ALL)
