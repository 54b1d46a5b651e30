"""The argument parser of the chainsym command line: one sub-command per group module."""

from __future__ import annotations

import argparse

from .. import __version__
from ..model.vocabulary import LAWS
from .build import cmd_doctor, cmd_generate, cmd_prune
from .derivation import cmd_check, cmd_latex, cmd_show
from .run import cmd_simulate
from .sweep import add_parser as add_sweep

FAST_HELP = ("compile with -ffast-math: agent loops vectorised with the vector libm; results "
             "differ from the strict build in the last digits")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="chainsym", description="Distributed tracking controllers "
                                "for fleets of nonholonomic robots: spec -> SymPy -> CasADi -> C.")
    p.add_argument("--version", action="version", version=f"chainsym {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("check", help="validate a spec and run every derivation check")
    c.add_argument("spec")
    c.set_defaults(func=cmd_check)

    s = sub.add_parser("show", help="print derived quantities (text, LaTeX or JSON)")
    s.add_argument("spec")
    s.add_argument("quantity", nargs="*", help="names (default: all)")
    s.add_argument("--format", choices=["text", "latex", "json"], default="text")
    s.set_defaults(func=cmd_show)

    la = sub.add_parser("latex", help="write a standalone LaTeX document of the derivation")
    la.add_argument("spec")
    la.add_argument("-o", "--output", required=True, help="FILE.tex")
    la.add_argument("--pdf", action="store_true", help="also run pdflatex when present")
    la.set_defaults(func=cmd_latex)

    g = sub.add_parser("generate", help="emit, compile and cache the controller code")
    g.add_argument("spec")
    g.add_argument("--force", action="store_true", help="rebuild even on a cache hit")
    g.add_argument("--backend", choices=["compiled", "vm"], default="compiled")
    g.add_argument("--fast-math", action="store_true", dest="fast_math", help=FAST_HELP)
    g.set_defaults(func=cmd_generate)

    pr = sub.add_parser("prune", help="remove cache entries this chainsym can never use again")
    pr.add_argument("--root", help="cache root (default: $CHAINSYM_GENERATED or generated/)")
    pr.add_argument("--dry-run", action="store_true", dest="dry_run",
                    help="list what would be removed")
    pr.set_defaults(func=cmd_prune)

    d = sub.add_parser("doctor", help="report the compiler and library versions")
    d.set_defaults(func=cmd_doctor)

    sm = sub.add_parser("simulate", help="simulate the team under one law")
    sm.add_argument("spec")
    sm.add_argument("--law", choices=LAWS)
    sm.add_argument("--t-final", type=float, dest="t_final")
    sm.add_argument("--dt", type=float)
    sm.add_argument("--record-every", type=int, dest="record_every")
    sm.add_argument("--out", help="results folder (default results/<name>/<law>)")
    sm.add_argument("--backend", choices=["compiled", "vm"], default="compiled")
    sm.add_argument("--threads", default="1",
                    help="OpenMP threads over agents, or auto (the usable cores); used from "
                         "256 agents on, with results identical to one thread")
    sm.add_argument("--fast-math", action="store_true", dest="fast_math", help=FAST_HELP)
    sm.add_argument("--no-plots", action="store_true")
    sm.add_argument("--quiet", action="store_true")
    sm.set_defaults(func=cmd_simulate)

    add_sweep(sub)
    return p
