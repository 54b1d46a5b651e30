"""``chainsym check``, ``show`` and ``latex``: the derivation, its checks and its report."""

from __future__ import annotations

import shutil
import sys

from pathlib import Path

from ..errors import BuildError, SpecError
from .common import atomic_write, load, table, write_target


def cmd_check(args) -> int:
    from ..derivation.derive import derive
    from ..runtime.graph import build_csr
    spec = load(args.spec)
    d = derive(spec)
    rows = [[c.name, "pass" if c.passed else "FAIL", c.figure] for c in d.checks]
    fixes = [(c.name, c.fix or "see the figure") for c in d.checks if not c.passed]
    if spec.network is None or not spec.network.schedule:
        graph_ok, figure = _graph_row(spec, build_csr(spec.graph, spec.m))
        rows.append(["graph: every agent reachable from the leader",
                     "pass" if graph_ok else "FAIL", figure])
        if not graph_ok:
            fixes.append((rows[-1][0], "graph: add edges towards the agents not reached, or "
                          "let them hear the leader (graph.leader)"))
    else:
        graph_ok = True
    net = _network_rows(spec)
    rows += [[name, status, figure] for name, status, figure, _ in net]
    for name, status, _, _ in net:
        if status == "FAIL":
            fixes.append((name, _NETWORK_FIX.get(name.split(":")[0],
                                                 "see docs/spec.md, network")))
    print(f"{spec.name}: form {spec.form}, n = {spec.n}, {spec.m} agents "
          f"(derivation {d.seconds:.2f} s)")
    print(table(rows, ["check", "result", "figure"]))
    for name, fix in fixes:
        print(f"FAIL {name}: fix: {fix}")
    for c in d.checks:
        if c.detail.startswith("warning: "):
            print(c.detail, file=sys.stderr)
        elif not c.passed and "changes sign between" in c.detail:
            print(f"{c.name}: {c.detail.split('; ', 1)[-1]}")
    from ..runtime.network import network_warnings
    for text in network_warnings(spec):
        print(f"warning: {text}", file=sys.stderr)
    ok = d.passed and graph_ok and all(status != "FAIL" for _, status, _, _ in net)
    print("all checks pass" if ok else "some checks FAIL")
    return 0 if ok else 2


#: the fixes of the network rows that can fail, by the row's name before its colon
_NETWORK_FIX = {
    "graphs together (joint)": "graph or network.schedule: add edges towards the agents not "
                               "reached in any graph, or let them hear the leader in one",
    "network": "network.delay: a shorter delay (fewer steps of history), or a larger "
               "simulation.dt",
}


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


def _network_rows(spec) -> list[tuple[str, str, str, str]]:
    """(name, pass|warn|FAIL, figure, detail) of the network block's rows: with a schedule
    one per graph in force (a graph may leave agents unreachable: warn) and one for all of
    them together (FAIL if the leader misses an agent in every graph); with a network block
    one for the delay's history and the settings."""
    from ..model.limits import MAX_RING_BYTES
    from ..runtime import network as nw
    net = spec.network
    if net is None:
        return []
    rows = []
    if net.schedule:
        dt = spec.simulation.dt
        for r, (step, g) in enumerate(nw.graphs_in_force(spec)):
            where = ("graph from t = 0" if r == 0 else
                     f"graph from t = {step * dt:g} s (network.schedule[{r - 1}])")
            reached, figure = _graph_row(spec, g)
            detail = "" if reached else ("warning: these agents are not reached while this "
                                         "graph is in force")
            rows.append((f"{where}: every agent reachable from the leader",
                         "pass" if reached else "warn", figure, detail))
        missing = nw.joint_unreachable(spec)
        figure = (f"{spec.m - len(missing)} of {spec.m} agents reached over "
                  f"{len(net.schedule) + 1} graphs")
        if missing:
            figure += f"; not reached: {nw.shown(missing, 5)}"
        rows.append(("graphs together (joint): every agent reachable from the leader",
                     "FAIL" if missing else "pass", figure, ""))
    law = spec.controller.law
    size = nw.memory_bytes(spec, law)
    if net.exchanges:
        figure = (f"delay {net.delay_steps(spec.simulation.dt)} steps "
                  f"({net.delay or 0.0:g} s), history {_bytes(size)} ({law} law); loss "
                  f"{net.loss or 0.0:g}; noise {net.noise or 0.0:g}; seed {net.seed}")
    else:
        figure = "ideal exchange (no delay, loss or noise given), no history"
    figure += f"; {len(net.schedule)} switch(es)"
    rows.append(("network: delay history fits in memory",
                 "pass" if size <= MAX_RING_BYTES else "FAIL", figure, ""))
    return rows


def _bytes(size: int) -> str:
    for unit, scale in (("GiB", 1024 ** 3), ("MiB", 1024 ** 2), ("KiB", 1024)):
        if size >= scale:
            return f"{size / scale:.3g} {unit}"
    return f"{size} B"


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
        **({"network": _network_text(spec)} if spec.network is not None else {}),
    }


def _network_text(spec) -> str:
    net, dt = spec.network, spec.simulation.dt
    parts = ([f"delay {net.delay_steps(dt)} steps", f"loss {net.loss or 0.0:g}",
              f"noise {net.noise or 0.0:g}", f"seed {net.seed}"] if net.exchanges
             else ["ideal exchange"])
    parts.append(f"{len(net.schedule)} switch(es)" + (
        " at t = " + ", ".join(f"{s.step * dt:g}" for s in net.schedule[:6])
        + (", ..." if len(net.schedule) > 6 else "") if net.schedule else ""))
    return ", ".join(parts)


def cmd_latex(args) -> int:
    from ..derivation.derive import derive
    from ..report.latex import compile_pdf, latex_document
    spec = load(args.spec)
    out = Path(args.output)
    write_target(out)                   # refused before the derivation, not after it
    if args.pdf and shutil.which("pdflatex") is None:
        raise BuildError("--pdf needs pdflatex, which is not on PATH (nothing was written)",
                         "install texlive-latex-base, or drop --pdf for the .tex alone")
    d = derive(spec)
    from ..report.latex_spec import spec_sections
    from ..runtime.graph import build_csr
    checks = [(c.name, c.passed, c.figure,
               c.detail if c.passed or not c.fix else
               "; ".join(filter(None, [c.detail, f"fix: {c.fix}"]))) for c in d.checks]
    if spec.network is None or not spec.network.schedule:
        graph_ok, figure = _graph_row(spec, build_csr(spec.graph, spec.m))
        checks.append(("graph: every agent reachable from the leader", graph_ok, figure, ""))
    checks += [(name, status != "FAIL", figure, detail)
               for name, status, figure, detail in _network_rows(spec)]
    preface, sections = spec_sections(spec, d)
    from ..report.latex_readable import coordinates_note, readable_quantities, symbol_names
    text = latex_document(f"chainsym derivation: {spec.name}", _spec_summary(spec),
                          readable_quantities(d), checks, list(d.errata), sections=sections,
                          preface=preface, names=symbol_names(d), note=coordinates_note(d))
    atomic_write(out, text)
    print(f"wrote {out}")
    if args.pdf:
        pdf = compile_pdf(out)
        if pdf is None:                 # pdflatex went away since the check above
            raise BuildError(f"pdflatex is no longer on PATH: {out} is written, no PDF",
                             "install texlive-latex-base and compile the .tex")
        print(f"wrote {pdf}")
    return 0
