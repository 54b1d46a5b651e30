"""``chainsym check``, ``show`` and ``latex``: the derivation, its checks and its report."""

from __future__ import annotations

import sys

from pathlib import Path

from ..errors import SpecError
from .common import atomic_write, load, table, write_target


def cmd_check(args) -> int:
    from ..derivation.derive import derive
    from ..runtime.graph import build_csr
    spec = load(args.spec)
    d = derive(spec)
    rows = [[c.name, "pass" if c.passed else "FAIL", c.figure] for c in d.checks]
    graph_ok, figure = _graph_row(spec, build_csr(spec.graph, spec.m))
    rows.append(["graph: every agent reachable from the leader",
                 "pass" if graph_ok else "FAIL", figure])
    print(f"{spec.name}: form {spec.form}, n = {spec.n}, {spec.m} agents "
          f"(derivation {d.seconds:.2f} s)")
    print(table(rows, ["check", "result", "figure"]))
    for c in d.checks:
        if c.detail.startswith("warning: "):
            print(c.detail, file=sys.stderr)
        elif not c.passed and "changes sign between" in c.detail:
            print(f"{c.name}: {c.detail.split('; ', 1)[-1]}")
    ok = d.passed and graph_ok
    print("all checks pass" if ok else "some checks FAIL")
    return 0 if ok else 2


def _graph_row(spec, g) -> tuple[bool, str]:
    """Whether the leader reaches every agent (searched in the graph the engine uses; the
    spec loader refuses a graph that does not), and the figure shown."""
    reached = g.reachable()
    pinned = int((g.b > 0).sum())
    figure = (f"{int(reached.sum())} of {spec.m} agents reached, {g.n_edges} directed links, "
              f"{pinned} hear the leader")
    import numpy as np
    missing = [spec.agents.names[int(j)] for j in np.flatnonzero(~reached)]
    if missing:
        figure += f"; not reached: {', '.join(missing[:5])}" + (" ..." if len(missing) > 5
                                                                else "")
    return not missing, figure


def cmd_show(args) -> int:
    from ..derivation.derive import derive
    from ..report.show import render
    spec = load(args.spec)
    d = derive(spec, transversality=False)
    if getattr(args, "srepr", False) and args.format != "json":
        raise SpecError("--srepr", "applies to --format json only", "add --format json")
    print(render(d.quantities(), args.quantity or None, args.format,
                 srepr=getattr(args, "srepr", False)))
    return 0


def _spec_summary(spec) -> dict:
    return {
        "name": spec.name, "source": spec.source, "form": spec.form, "n": spec.n,
        "agents": spec.m, "law": spec.controller.law,
        "eps": ", ".join(sorted({", ".join(f"{v:g}" for v in eps)
                                 for eps in spec.agents.distinct("eps")})[:4]),
        "graph": f"{'directed' if spec.graph.directed else 'undirected'}, "
                 f"{len(spec.graph.edges)} edges, leader heard by {len(spec.graph.leader)}",
        "smoothing": f"decay {spec.controller.decay}, floor {spec.controller.floor}",
        "simulation": f"t_final {spec.simulation.t_final}, dt {spec.simulation.dt}",
        "hash": spec.hash[:16],
    }


def cmd_latex(args) -> int:
    from ..derivation.derive import derive
    from ..report.latex import compile_pdf, latex_document
    spec = load(args.spec)
    out = Path(args.output)
    write_target(out)                   # refused before the derivation, not after it
    d = derive(spec)
    from ..report.latex import spec_sections
    from ..runtime.graph import build_csr
    checks = [(c.name, c.passed, c.figure, c.detail) for c in d.checks]
    graph_ok, figure = _graph_row(spec, build_csr(spec.graph, spec.m))
    checks.append(("graph: every agent reachable from the leader", graph_ok, figure, ""))
    preface, sections = spec_sections(spec, d)
    text = latex_document(f"chainsym derivation: {spec.name}", _spec_summary(spec),
                          d.quantities(), checks, list(d.errata), sections=sections,
                          preface=preface)
    atomic_write(out, text)
    print(f"wrote {out}")
    if args.pdf:
        pdf = compile_pdf(out)
        if pdf is None:
            print("pdflatex not found: no PDF made (install texlive-latex-base)")
        else:
            print(f"wrote {pdf}")
    return 0
