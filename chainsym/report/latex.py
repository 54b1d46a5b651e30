"""A standalone LaTeX report of one derivation: inputs, derived quantities, checks, errata.

The document uses only packages of Debian's ``texlive-latex-base`` (amsmath, graphicx and
geometry are all in it; checked on Debian 12) and matrices as ``array`` inside ``\\left(
\\right)``, which has no column limit. It has no date, so the output is stable for golden
tests. ``compile_pdf`` runs pdflatex in a temporary folder and renames the PDF into place.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import unicodedata
from pathlib import Path
from typing import Iterable

import sympy as sp

from ..errors import OutputError
from .show import LATEX_SYMBOLS, QUANTITIES, as_sympy

PDFLATEX_TIMEOUT = 180.0   # seconds

# Rough widths in "characters" of math; a line of the 17 cm text block holds about 95.
_DISPLAY_WIDTH = 90       # up to this: plain display math
_SCALED_WIDTH = 180       # up to this: display math scaled down to the line width
_ENTRY_MAX_CHARS = 6000   # longer entries are not printed (TeX would choke or be unreadable)

_TEXT_ESCAPES = {
    "\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
    "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
    "<": r"\textless{}", ">": r"\textgreater{}", "|": r"\textbar{}",
    # brackets in braces: a cell or item starting with "[" would be read as an optional argument
    "[": "{[}", "]": "{]}", '"': "{''}",
}
_TEXT_RE = re.compile("|".join(re.escape(k) for k in _TEXT_ESCAPES))


def escape_text(value: object) -> str:
    """``value`` as LaTeX text: special characters escaped, non-ASCII reduced to ASCII."""
    s = unicodedata.normalize("NFKD", str(value))
    s = "".join(ch if ord(ch) < 128 else ("" if unicodedata.combining(ch) else "?") for ch in s)
    s = "".join(ch if ch >= " " or ch == "\n" else " " for ch in s)
    return _TEXT_RE.sub(lambda mo: _TEXT_ESCAPES[mo.group(0)], s)


def _latex(expr) -> str:
    return " ".join(sp.latex(expr, mat_delim="(", mat_str="array", long_frac_ratio=2).split())


def _visible_width(tex: str) -> int:
    """A crude width estimate: characters left after dropping commands and braces."""
    s = re.sub(r"\\(left|right|begin\{array\}\{[a-z]*\}|end\{array\})", "", tex)
    s = re.sub(r"\\[a-zA-Z]+", "x", s)
    return len(re.sub(r"[{}^_\s]", "", s))


def _breakable(tex: str) -> str:
    """Inline math TeX can break at + and -: drop \\left/\\right, which would make groups."""
    return re.sub(r"\\(?:left|right)(?=[()\[\]|])", "", tex)


def _quantity_block(name: str, obj: object) -> str:
    expr = as_sympy(obj)
    lhs = LATEX_SYMBOLS.get(name, r"\mathrm{" + escape_text(name) + "}")
    head = (r"\subsection*{\texttt{" + escape_text(name) + "}}\n"
            + (escape_text(QUANTITIES[name]) + ".\n" if name in QUANTITIES else ""))
    tex = _latex(expr)
    if isinstance(expr, sp.MatrixBase):
        rows = [max(1, sum(_visible_width(_latex(e)) + 2 for e in expr.row(i)))
                for i in range(expr.rows)] or [1]
        width = max(rows) + _visible_width(lhs)
    else:
        width = _visible_width(tex) + _visible_width(lhs)
    if len(tex) <= _ENTRY_MAX_CHARS and width <= _DISPLAY_WIDTH:
        return head + r"\[ " + lhs + " = " + tex + r" \]" + "\n"
    if len(tex) <= _ENTRY_MAX_CHARS and width <= _SCALED_WIDTH:
        return (head + r"\[ \resizebox{\linewidth}{!}{$\displaystyle " + lhs + " = " + tex
                + r"$} \]" + "\n")
    # too wide for one display: one breakable inline formula per entry
    parts = [head]
    if isinstance(expr, sp.MatrixBase):
        vector = 1 in expr.shape
        parts.append(f"A {expr.rows} by {expr.cols} matrix, shown entry by entry; "
                     "entries not listed are zero.\n")
        entries = [((i, j), expr[i, j]) for i in range(expr.rows) for j in range(expr.cols)]
    else:
        vector = True
        entries = [(None, expr)]
    parts.append("{\\raggedright\n")
    for ij, e in entries:
        if ij is not None and e == 0:
            continue
        if ij is None:
            sub = lhs
        else:
            index = str(max(ij) + 1) if vector else f"{ij[0] + 1},{ij[1] + 1}"
            sub = "{" + lhs + "}_{" + index + "}"
        body = _breakable(_latex(e))
        if len(body) > _ENTRY_MAX_CHARS:
            parts.append(f"${sub}$: an expression of {len(body)} characters, too long to "
                         f"print here (see \\texttt{{chainsym show {escape_text(name)}}}).\\par\n")
        else:
            parts.append(f"${sub} = {body}$\\par\\smallskip\n")
    parts.append("}\n")
    return "".join(parts)


def _tabular(spec: str, header: list[str], rows: Iterable[list[str]], per_table: int = 40) -> str:
    rows = list(rows)
    out = []
    for s in range(0, max(len(rows), 1), per_table):
        out.append("\\begin{tabular}{" + spec + "}\n\\hline\n" + " & ".join(header)
                   + " \\\\\n\\hline\n")
        for r in rows[s:s + per_table]:
            out.append(" & ".join(r) + " \\\\\n")
        out.append("\\hline\n\\end{tabular}\n\n")
    return "".join(out)


def _summary_value(value: object, limit: int = 400) -> str:
    if isinstance(value, (list, tuple)):
        text = ", ".join(str(v) for v in value)
        text = f"[{text}]"
    elif isinstance(value, dict):
        text = ", ".join(f"{k}: {v}" for k, v in value.items())
    else:
        text = str(value)
    if len(text) > limit:
        text = text[:limit] + f" ... ({len(text)} characters)"
    return escape_text(text)


PAPER_TITLE = ("Distributed Tracking Control of Multiple Nonholonomic Mechanical Systems "
               "with Non-ideal Nonholonomic Constraints")

# ASCII maths of chainsym's messages and its LaTeX (longest patterns first)
_PROSE_MATH = [
    (r"dM~/dt", r"\dot{\tilde M}"), (r"T\^T M T", r"T^\top M T"),
    (r"\|det ([A-Z])~?\|", None), (r"(?<![A-Za-z])([A-Z])~", None),
    (r"\b([A-Z])\^T\b", None),
    (r"\beps(?=\b|=)", r"\varepsilon"), (r"\bDelta\b", r"\Delta"),
    (r"\bdelta_k\b", r"\delta_k"), (r"\bbeta'", r"\dot\beta"), (r"\bbeta\b", r"\beta"),
    (r"\bchi\b", r"\chi"), (r"\bxi'", r"\dot\xi"), (r"\bxi\b", r"\xi"),
    (r"\b([a-z])_?([0-9]+|[jkd])(d?)\b", None), (r"\bx_d\b", "x_d"),
]
_PROSE_RE = re.compile("|".join(f"(?:{p})" for p, _ in _PROSE_MATH))


def _prose_math(token: str) -> str:
    for pat, tex in _PROSE_MATH:
        mo = re.fullmatch(pat, token)
        if not mo:
            continue
        if tex is not None:
            return tex
        if pat.startswith(r"\|det"):
            return r"|\det \tilde " + mo.group(1) + "|" if "~" in token else \
                r"|\det " + mo.group(1) + "|"
        if pat.startswith(r"(?<![A-Za-z])"):
            return r"\tilde " + mo.group(1)
        if pat.startswith(r"\b([A-Z])\^T"):
            return mo.group(1) + r"^\top"
        base, sub, d = mo.groups()
        return f"{base}_{{{sub}{d}}}" if len(sub + d) > 1 else f"{base}_{sub}"
    return escape_text(token)


def prose(text: object) -> str:
    """chainsym's ASCII message ``text`` as LaTeX: B~ as \\tilde B, eps as \\varepsilon,
    x3 as x_3, ... in math mode, the rest escaped."""
    text = str(text)
    out, at = [], 0
    for mo in _PROSE_RE.finditer(text):
        out.append(escape_text(text[at:mo.start()]))
        out.append("$" + _prose_math(mo.group(0)) + "$")
        at = mo.end()
    out.append(escape_text(text[at:]))
    return "".join(out)


def latex_document(title: str, spec_summary: dict, quantities: dict[str, object],
                   checks: list[tuple[str, bool, str, str]], errata: list[str],
                   sections: list[tuple[str, str]] | None = None,
                   preface: str | None = None) -> str:
    """The report as LaTeX source. ``checks`` rows are (name, passed, figure, detail);
    ``sections`` are (title, LaTeX body) placed after the inputs (the laws, parameter
    values, agents and graph of ``spec_sections``); ``preface`` (LaTeX) opens the
    document."""
    out = [
        "% autogenerated by chainsym; do not edit\n",
        "\\documentclass[a4paper,10pt]{article}\n",
        "\\usepackage[margin=2cm]{geometry}\n",
        "\\usepackage{amsmath}\n",
        "\\usepackage{graphicx}\n",
        "\\setlength{\\parindent}{0pt}\n",
        "\\setlength{\\parskip}{4pt}\n",
        "\\sloppy\n",
        "\\title{" + escape_text(title) + "}\n",
        "\\author{generated by chainsym}\n",
        "\\date{}\n",
        "\\begin{document}\n",
        "\\maketitle\n\n",
        (preface + "\n\n") if preface else "",
        "\\section{Inputs}\n",
    ]
    rows = [[escape_text(k), _summary_value(v)] for k, v in spec_summary.items()]
    out.append(_tabular("|l|p{12cm}|", ["\\textbf{field}", "\\textbf{value}"], rows)
               if rows else "No inputs given.\n\n")

    for sec_title, body in sections or []:
        out.append("\\section{" + escape_text(sec_title) + "}\n" + body + "\n")

    out.append("\\section{Derived quantities}\n")
    known = [n for n in QUANTITIES if n in quantities]
    for name in known + [n for n in quantities if n not in QUANTITIES]:
        out.append(_quantity_block(name, quantities[name]))
    if not quantities:
        out.append("None.\n")

    out.append("\n\\section{Checks}\n")
    n_fail = sum(1 for c in checks if not c[1])
    out.append(f"{len(checks)} checks, {n_fail} failed.\n\n" if checks else "No checks ran.\n\n")
    rows = [[prose(name), "pass" if ok else "\\textbf{FAIL}", prose(fig),
             prose(detail)] for name, ok, fig, detail in checks]
    if rows:
        out.append(_tabular("|p{4.2cm}|l|p{2.6cm}|p{7.2cm}|",
                            ["\\textbf{check}", "\\textbf{result}", "\\textbf{figure}",
                             "\\textbf{detail}"], rows))

    out.append("\\section{Report errata that apply}\n")
    if errata:
        out.append("\\begin{itemize}\n")
        out.extend("\\item{} " + prose(e) + "\n" for e in errata)
        out.append("\\end{itemize}\n")
    else:
        out.append("None apply to this spec.\n")
    out.append("\n\\end{document}\n")
    return "".join(out)


def _log_tail(log: str, lines: int = 15) -> str:
    text = [ln for ln in log.splitlines() if ln.strip()]
    first_error = next((i for i, ln in enumerate(text) if ln.startswith("!")), None)
    if first_error is not None:
        return "\n".join(text[first_error:first_error + lines])
    return "\n".join(text[-lines:])


def compile_pdf(tex_path: Path) -> Path | None:
    """Compile ``tex_path`` with pdflatex; the PDF goes next to it. None without pdflatex."""
    exe = shutil.which("pdflatex")
    if exe is None:
        return None
    tex_path = Path(tex_path)
    pdf_path = tex_path.with_suffix(".pdf")
    with tempfile.TemporaryDirectory(prefix="chainsym-latex-") as tmp:
        work = Path(tmp)
        try:
            shutil.copyfile(tex_path, work / "report.tex")
        except OSError as exc:
            raise OutputError(f"cannot read {tex_path}: {exc.strerror or exc}") from exc
        cmd = [exe, "-interaction=nonstopmode", "-halt-on-error", "-no-shell-escape",
               "report.tex"]
        try:
            proc = subprocess.run(cmd, cwd=work, stdin=subprocess.DEVNULL,
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  timeout=PDFLATEX_TIMEOUT)
        except subprocess.TimeoutExpired as exc:
            raise OutputError(f"pdflatex did not finish within {PDFLATEX_TIMEOUT:.0f} s on "
                              f"{tex_path}", hint="compile the .tex by hand") from exc
        log_file = work / "report.log"
        log = (log_file.read_text(errors="replace") if log_file.exists()
               else proc.stdout.decode(errors="replace"))
        built = work / "report.pdf"
        if proc.returncode != 0 or not built.exists():
            err = OutputError(f"pdflatex failed on {tex_path} (exit {proc.returncode}): "
                              + _log_tail(log),
                              hint="the .tex is kept; compile it by hand to see the full log")
            err.log_tail = _log_tail(log)
            raise err
        try:
            fd, tmp_pdf = tempfile.mkstemp(dir=pdf_path.parent, prefix=f".{pdf_path.stem}.",
                                           suffix=".tmp")
            os.close(fd)
            try:
                shutil.copyfile(built, tmp_pdf)
                os.chmod(tmp_pdf, 0o644)
                os.replace(tmp_pdf, pdf_path)
            except BaseException:
                if os.path.exists(tmp_pdf):
                    os.unlink(tmp_pdf)
                raise
        except OSError as exc:
            raise OutputError(f"cannot write {pdf_path}: {exc.strerror or exc}") from exc
    return pdf_path


# ---- the spec's own sections: the laws with its quantities, values, agents, graph ------------
def _num(v: float) -> str:
    return f"{float(v):g}"


def _vec(vals) -> str:
    vals = list(vals)
    return _num(vals[0]) if len(vals) == 1 else "(" + ", ".join(_num(v) for v in vals) + ")"


def _math_list(exprs) -> str:
    return ", ".join("$" + _latex(e) + "$" for e in exprs)


def spec_sections(spec, d, delta=None) -> tuple[str, list[tuple[str, str]]]:
    """(preface, sections) of the report of ``spec`` and its derivation ``d``: the paper
    named by its title, the three laws written with this spec's quantities, the parameter
    values, the agents and the graph. ``delta``: the bounds on |x_d'| when known (else
    the spec's value or 'auto')."""
    model, ctl = spec.model, spec.controller
    n = spec.n
    preface = ("This document is chainsym's derivation for the spec \\texttt{"
               + escape_text(spec.name) + "}. It implements the controllers of the report "
               "``" + escape_text(PAPER_TITLE) + "'' (called ``the report'' below; equation "
               "numbers such as (13) or (44) are the report's). Where the report's printed "
               "equations are wrong, chainsym uses the corrected forms listed in the last "
               "section.")
    if spec.description:
        preface += "\n\n\\textit{Spec description:} " + escape_text(spec.description.strip())
    gamma = ctl.gamma if ctl.gamma is not None else None
    if gamma is not None:
        gam_tex = r"\gamma = (" + ", ".join(_latex(g) for g in gamma) + ")"
    else:
        gam_tex = (r"\gamma = \left|\mathrm{blockdiag}(1, e^{-f_1 N})\right| \gamma_{\mathrm{raw}},"
                   r"\quad \gamma_{\mathrm{raw}} = ("
                   + ", ".join(_latex(g) for g in d.gamma_raw) + ")")
    if delta is not None:
        delta_tex = r"\delta = " + _vec(delta)
    elif ctl.delta is not None:
        delta_tex = r"\delta = " + _vec(ctl.delta)
    else:
        delta_tex = (r"\delta_k \ge \sup_t |\dot x_{d,k}(t)| \text{ (``auto'': chainsym "
                     r"bounds it from a pass over the leader's path)}")
    kin = (
        "Each agent $j$ forms the neighbour sum from the transformed states $z_i = x_i "
        "\\cdot f(\\beta_i)^{-1}$ it hears ($a_{ji}$ the graph's weights, $b_j$ the leader's):\n"
        "\\begin{align*}\n"
        r"e_j &= \sum_i a_{ji}\,(z_j - z_i) + b_j\,(z_j - x_d),\\" "\n"
        r"\Delta_{jk} &= \frac{(\gamma_k + \delta_k)\, e_{jk}}{\sqrt{e_{jk}^2 + e^{-c t} + "
        r"\mu^2}},\qquad c = " + _num(ctl.decay) + r",\ \mu^2 = " + _num(ctl.floor)
        + r",\ k = 1, \dots, "
        + str(n) + r",\\" "\n"
        r"\begin{pmatrix} \eta_j \\ -\dot\beta_j \end{pmatrix} &= -\chi_j^{-1}\,(e_j + "
        r"\Delta_j), \qquad \chi = M_z G \text{ (section ``Derived quantities'')},"
        "\n\\end{align*}\n"
        "with $\\varepsilon = " + _vec(spec.agents[0].eps if spec.agents else ()) + "$, $"
        + gam_tex + "$ and $" + delta_tex + "$. "
        "This is the report's law (13) with $+\\Delta$ (see the errata).\n")
    if spec.form == "A":
        p = len(model.inertia_parameters)
        kin += ("The kinematic law commands the velocities $u = T(q)\\,\\eta$; the chained "
                "coordinates are $x = (" + ", ".join(_latex(e) for e in model.chained_state)
                + ")$.\n")
        common = (r"\tilde v_j = v_j - \eta_j, \qquad \Lambda_j = \chi_j[:, 1{:}2]^\top e_j,"
                  r"\qquad \rho = " + _latex(model.disturbance_bound))
        ada = ("\\begin{align*}\n" + common + r",\\" "\n"
               r"\tau_j &= \tilde B^{-1}\big(-K \tilde v_j + Y \hat a_j - \rho\,"
               r"\mathrm{sign}(\tilde v_j) - \Lambda_j\big),\\" "\n"
               r"\dot{\hat a}_j &= -\Gamma\, Y^\top \tilde v_j," "\n\\end{align*}\n"
               "with $K = " + _vec(ctl.K) + "$, $\\Gamma = " + _vec(ctl.Gamma)
               + "$, $a = (" + ", ".join(model.inertia_parameters) + ")$ "
               "and $\\hat a_j(0)$ per agent in the agents' table; $\\tilde B$ and $Y$ are "
               "derived below.\n")
        ada = ada.replace("\\begin{align*}\n" + common, "\\begin{align*}\n&" + common)
        rob = ("\\begin{align*}\n"
               r"\tau_j &= \tilde B^{-1}\big(-K \tilde v_j + Y \bar a_j - \gamma_a\, Y\,"
               r"\mathrm{sign}(Y^\top \tilde v_j) - \rho\,\mathrm{sign}(\tilde v_j) - "
               r"\Lambda_j\big)" "\n\\end{align*}\n"
               "with $\\gamma_a = " + _num(ctl.gamma_a) + "$, $K = " + _vec(ctl.K)
               + "$ and the nominal $\\bar a_j$ in the agents' table.\n")
        laws = (f"\\subsection*{{Kinematic law}}\n{kin}\\subsection*{{Adaptive law}}\n{ada}"
                f"\\subsection*{{Robust law}}\n{rob}")
        del p
    else:
        laws = ("\\subsection*{Kinematic law}\n" + kin + "A form-B spec is already in chained "
                "form, $\\dot x = g_1(x) v_1 + g_2 v_2 + \\phi$ with $v = \\eta$; the dynamic "
                "(adaptive and robust) laws need a form-A model and do not apply.\n")
    laws = f"The spec's default law is \\texttt{{{escape_text(ctl.law)}}}.\n\n" + laws
    # parameter values
    rows = []
    for name, val in getattr(model, "parameters", ()):
        rows.append([f"model parameter ${_latex(sp.Symbol(name))}$", _num(val)])
    eps = sorted({_vec(e) for e in spec.agents.distinct("eps")})
    rows += [["$\\varepsilon$", ", ".join(eps)],
             ["$\\gamma$", "auto (derived)" if ctl.gamma is None else _math_list(ctl.gamma)],
             ["$\\delta$", _vec(delta) if delta is not None else
              (_vec(ctl.delta) if ctl.delta is not None else "auto")],
             ["smoothing decay $c$", _num(ctl.decay)], ["smoothing floor $\\mu^2$",
                                                         _num(ctl.floor)]]
    if spec.form == "A":
        rows += [["$K$", _vec(ctl.K)], ["$\\Gamma$", _vec(ctl.Gamma)],
                 ["$\\gamma_a$", _num(ctl.gamma_a)]]
    sim = spec.simulation
    rows += [["leader velocities", _math_list(spec.leader.velocities)],
             ["leader initial state", _vec(spec.leader.init)],
             ["$t_{\\mathrm{final}}$, $\\Delta t$, record every",
              f"{_num(sim.t_final)} s, {_num(sim.dt)} s, {sim.record_every} steps"]]
    values = _tabular("|l|p{11cm}|", ["\\textbf{quantity}", "\\textbf{value}"], rows)
    # agents
    init_name = "$q_0$ (" + ", ".join(escape_text(c) for c in model.configuration) + ")" \
        if spec.form == "A" else "$x_0$"
    header = ["\\textbf{agent}", init_name, "$\\beta_0$", "$\\varepsilon$"]
    par_names = list(getattr(model, "parameter_names", ()))
    if spec.form == "A":
        header += ["parameters (" + ", ".join(f"${_latex(sp.Symbol(p))}$" for p in par_names)
                   + ")", "$\\hat a(0)$", "$\\bar a$"]
    arows = []
    shown = spec.agents[:60]
    for a in shown:
        r = [escape_text(a.name), _vec(a.init), _vec(a.beta0), _vec(a.eps)]
        if spec.form == "A":
            r += [_vec(a.parameters), _vec(a.a_hat0) if a.a_hat0 else "--",
                  _vec(a.a_bar) if a.a_bar else "--"]
        arows.append(r)
    agents = _tabular("|" + "l|" * len(header), header, arows)
    if spec.m > len(shown):
        agents += f"\\dots{{}} and {spec.m - len(shown)} more agents.\n"
    # graph
    names = spec.agents.names
    grows = [[escape_text(names[i]), escape_text(names[j]), _num(w)]
             for i, j, w in spec.graph.edges[:120]]
    graph = (("Undirected" if not spec.graph.directed else "Directed") + " graph, "
             f"{len(spec.graph.edges)} links; an undirected link carries $a_{{ji}} = a_{{ij}}$ "
             "in both directions, a directed link from $i$ to $j$ means $j$ hears $i$.\n\n"
             + _tabular("|l|l|l|", ["\\textbf{from} $i$", "\\textbf{to} $j$",
                                    "$a_{ji}$"], grows)
             + "Leader weights: " + ", ".join(f"$b_{{{escape_text(names[j])}}} = {_num(w)}$"
                                              for j, w in spec.graph.leader) + "; every other "
             "agent has $b_j = 0$.\n")
    return preface, [("The control laws", laws), ("Parameter values", values),
                     ("Agents", agents), ("Communication graph", graph)]
