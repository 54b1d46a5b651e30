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
import tempfile
import unicodedata
from pathlib import Path
from typing import Iterable

import sympy as sp

from ..errors import OutputError
from ..tools import run_limited, seconds_from
from .latex_readable import Readable, latex_math, split_lines, visible_width
from .show import LATEX_SYMBOLS, QUANTITIES, as_sympy

PDFLATEX_TIMEOUT = 180.0   # seconds (CHAINSYM_PDFLATEX_TIMEOUT overrides)
TIMEOUT_ENV = "CHAINSYM_PDFLATEX_TIMEOUT"

# Rough widths in "characters" of math; a line of the 17 cm text block holds about 95.
_DISPLAY_WIDTH = 90       # up to this: plain display math
_SCALED_WIDTH = 125       # up to this: display math scaled down to the line width (>= 70%)
_ENTRY_MAX_CHARS = 6000   # longer entries are not printed on one line (TeX would choke)
_BROKEN_MAX_CHARS = 40000  # nor broken over lines (about two pages of one formula)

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


def _latex(expr, names: dict | None = None) -> str:
    return latex_math(expr, names)


def _visible_width(tex: str) -> int:
    return visible_width(tex)


#: Width of one line of a formula broken over lines (characters of visible math).
_LINE_WIDTH = 80


def _lines_block(lhs: str, expr, names) -> str:
    """``lhs = expr`` as displayed lines (an ``align*`` row per line), broken between terms
    (``latex_readable.split_lines``); a line that cannot be broken is scaled to the line."""
    lines = split_lines(expr, _LINE_WIDTH - _visible_width(lhs), names)
    rows = []
    for k, line in enumerate(lines):
        if _visible_width(line) > 2 * _DISPLAY_WIDTH:
            return ""                          # unbreakable and too wide: not printable
        if _visible_width(line) > _DISPLAY_WIDTH:
            line = r"\resizebox{0.85\linewidth}{!}{$\displaystyle " + line + "$}"
        rows.append((lhs + " &= " if k == 0 else r"&\quad ") + line)
    return "\\begin{align*}\n" + " \\\\\n".join(rows) + "\n\\end{align*}\n"


def _where(defs, names) -> str:
    """The named common subexpressions of a quantity, one aligned block."""
    if not defs:
        return ""
    return "where\n" + "".join(_entry_text(_latex(w), e, "", names) for w, e in defs)


def _entry_text(sub: str, e, name: str, names) -> str:
    tex = _latex(e, names)
    if len(tex) > _BROKEN_MAX_CHARS:
        block = ""
    elif _visible_width(tex) + _visible_width(sub) <= _DISPLAY_WIDTH:
        return r"\[ " + sub + " = " + tex + r" \]" + "\n"
    else:
        block = _lines_block(sub, e, names)
    if not block:
        return (f"${sub}$: an expression of {len(tex)} characters, too long to print here"
                + (f" (see \\texttt{{chainsym show {escape_text(name)}}})" if name else "")
                + ".\\par\n")
    return block


def _quantity_block(name: str, obj: object, names: dict | None = None) -> str:
    """One derived quantity: a display when it fits, else entry by entry, each broken over
    lines; a ``Readable`` quantity is followed by its named subexpressions."""
    defs: tuple = ()
    if isinstance(obj, Readable):
        expr, defs = obj.entries, obj.definitions
    else:
        expr = as_sympy(obj)
    lhs = LATEX_SYMBOLS.get(name, r"\mathrm{" + escape_text(name) + "}")
    head = (r"\subsection*{\texttt{" + escape_text(name) + "}}\n"
            + (prose(QUANTITIES[name]) + ".\n" if name in QUANTITIES else ""))
    tex = _latex(expr, names)
    if isinstance(expr, sp.MatrixBase):
        rows = [max(1, sum(_visible_width(_latex(e, names)) + 2 for e in expr.row(i)))
                for i in range(expr.rows)] or [1]
        width = max(rows) + _visible_width(lhs)
    else:
        width = _visible_width(tex) + _visible_width(lhs)
    where = _where(defs, names)
    if len(tex) <= _ENTRY_MAX_CHARS and width <= _DISPLAY_WIDTH:
        return head + r"\[ " + lhs + " = " + tex + r" \]" + "\n" + where
    if len(tex) <= _ENTRY_MAX_CHARS and width <= _SCALED_WIDTH:
        return (head + r"\[ \resizebox{\linewidth}{!}{$\displaystyle " + lhs + " = " + tex
                + r"$} \]" + "\n" + where)
    # too wide for one display: entry by entry, each broken over lines where long
    parts = [head]
    if isinstance(expr, sp.MatrixBase):
        vector = 1 in expr.shape
        parts.append(f"A {expr.rows} by {expr.cols} matrix, shown entry by entry; "
                     "entries not listed are zero.\n")
        entries = [((i, j), expr[i, j]) for i in range(expr.rows) for j in range(expr.cols)]
    else:
        vector = True
        entries = [(None, expr)]
    for ij, e in entries:
        if ij is not None and e == 0:
            continue
        if ij is None:
            sub = lhs
        else:
            index = str(max(ij) + 1) if vector else f"{ij[0] + 1},{ij[1] + 1}"
            sub = "{" + lhs + "}_{" + index + "}"
        parts.append(_entry_text(sub, e, name, names))
    parts.append(where)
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
    (r"\beps([0-9]+)\b", None), (r"\beps(?=\b|=)", r"\varepsilon"), (r"\bDelta\b", r"\Delta"),
    (r"\bdelta_k\b", r"\delta_k"), (r"\bbeta'", r"\dot\beta"), (r"\bbeta\b", r"\beta"),
    (r"\bchi\b", r"\chi"), (r"\bxi'", r"\dot\xi"), (r"\bxi\b", r"\xi"),
    (r"\beta'", r"\dot\eta"),
    (r"\b(theta|phi|psi|alpha|gamma|rho|tau|mu|eta|Gamma|Phi|Theta)(?:_([A-Za-z0-9]+))?"
     r"(~|\b)", None), (r"\b([A-Z])_([a-z0-9]+)\b", None),
    (r"\b([a-z])_?([0-9]+|[jkd])(d?)\b", None), (r"\bx_d\b", "x_d"),
    # code syntax: R**2, S^-1, m^2, [...]^T, 2*L
    (r"\b([A-Za-z]\w*)\*\*\(?(-?[0-9]+)\)?", None), (r"\^\(?(-?[0-9]+)\)?", None),
    (r"\^T\b", r"^\top"), (r"(?<=[\w)])\*(?=[\w(])", r"\,"),
]
_PROSE_RE = re.compile("|".join(f"(?:{p})" for p, _ in _PROSE_MATH))


def _prose_math(token: str) -> str:
    if token == "*":                                   # a product in code syntax
        return r"\,"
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
        if pat.startswith(r"\b(theta"):
            name, sub, tilde = mo.groups()
            head = ("\\tilde\\" if tilde == "~" else "\\") + name
            return head + (f"_{{{escape_text(sub)}}}" if sub else "")
        if pat.startswith(r"\b([A-Z])_"):
            return f"{mo.group(1)}_{{{escape_text(mo.group(2))}}}"
        if pat.startswith(r"\beps("):
            return r"\varepsilon_{" + mo.group(1) + "}"
        if pat.startswith(r"\b([A-Za-z]\w*)\*\*"):
            base, power = mo.groups()
            return (escape_text(base) if len(base) == 1 else
                    r"\mathrm{" + escape_text(base) + "}") + "^{" + power + "}"
        if pat.startswith(r"\^\("):
            return "^{" + mo.group(1) + "}"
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
                   preface: str | None = None, names: dict | None = None,
                   note: str = "") -> str:
    """The report as LaTeX source. ``checks`` rows are (name, passed, figure, detail);
    ``sections`` are (title, LaTeX body) placed after the inputs (the laws, parameter
    values, agents and graph of ``spec_sections``); ``preface`` (LaTeX) opens the
    document; ``names``: LaTeX names of symbols (``latex_readable.symbol_names``);
    ``note`` (LaTeX) opens the section of derived quantities."""
    out = [
        "% autogenerated by chainsym; do not edit\n",
        "\\documentclass[a4paper,10pt]{article}\n",
        "\\usepackage[margin=2cm]{geometry}\n",
        "\\usepackage{amsmath}\n",
        "\\allowdisplaybreaks\n",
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

    out.append("\\section{Derived quantities}\n" + note)
    known = [n for n in QUANTITIES if n in quantities]
    for name in known + [n for n in quantities if n not in QUANTITIES]:
        out.append(_quantity_block(name, quantities[name], names))
    if not quantities:
        out.append("None.\n")

    out.append(_checks_section(checks) + _errata_section(errata))
    out.append("\n\\end{document}\n")
    return "".join(out)


def _checks_section(checks: list[tuple[str, bool, str, str]]) -> str:
    """The section of checks: a count and a table of (check, result, figure, detail)."""
    out: list[str] = []
    out.append("\n\\section{Checks}\n")
    n_fail = sum(1 for c in checks if not c[1])
    out.append(f"{len(checks)} checks, {n_fail} failed.\n\n" if checks else "No checks ran.\n\n")
    rows = [[prose(name), "pass" if ok else "\\textbf{FAIL}", prose(fig),
             prose(detail)] for name, ok, fig, detail in checks]
    if rows:
        out.append(_tabular("|p{3.6cm}|l|p{4.4cm}|p{6.0cm}|",
                            ["\\textbf{check}", "\\textbf{result}", "\\textbf{figure}",
                             "\\textbf{detail}"], rows))
    return "".join(out)


def _errata_section(errata: list[str]) -> str:
    """The section of the report's errata that apply to this spec."""
    out: list[str] = []
    out.append("\\section{Report errata that apply}\n")
    if errata:
        out.append("\\begin{itemize}\n")
        out.extend("\\item{} " + prose(e) + "\n" for e in errata)
        out.append("\\end{itemize}\n")
    else:
        out.append("None apply to this spec.\n")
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
        seconds = seconds_from(TIMEOUT_ENV, PDFLATEX_TIMEOUT, OutputError)
        status, output = run_limited(cmd, work, seconds)
        if status is None:
            raise OutputError(f"pdflatex did not finish within {seconds:g} s on {tex_path} "
                              "(stopped, with what it started)",
                              f"set {TIMEOUT_ENV} to more seconds, or compile the .tex by hand")
        log_file = work / "report.log"
        log = (log_file.read_text(errors="replace") if log_file.exists()
               else output.decode(errors="replace"))
        built = work / "report.pdf"
        if status != 0 or not built.exists():
            err = OutputError(f"pdflatex failed on {tex_path} (exit {status}): "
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
