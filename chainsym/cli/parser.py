"""The argument parser of the chainsym command line: one sub-command per group module.

Every option shows its help and default (``--help`` of each sub-command, which also gives
examples); ``--debug`` is accepted before or after the sub-command."""

from __future__ import annotations

import argparse

from .. import __version__
from ..model.vocabulary import LAWS
from .build import cmd_doctor, cmd_export, cmd_generate, cmd_prune
from .derivation import cmd_check, cmd_latex, cmd_show
from .run import cmd_animate, cmd_simulate
from .sweep import add_parser as add_sweep

FAST_HELP = ("compile with -ffast-math: agent loops vectorised with the vector libm; results "
             "differ from the strict build in the last digits")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults shown after each option's help (unless the help states it, or the option is
    a switch that is off unless given); epilogs (the examples) kept as written."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default in (None, False, argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


def _debug_parent() -> argparse.ArgumentParser:
    """--debug for every sub-command (SUPPRESS: given before the sub-command, it is kept)."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks and the compiler's output")
    return p


def _sub(sub, name: str, help: str, examples: list[str], parents):
    epilog = "examples:\n" + "\n".join(f"  {e}" for e in examples)
    return sub.add_parser(name, help=help, description=help[0].upper() + help[1:] + ".",
                          epilog=epilog, formatter_class=_Formatter, parents=parents)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="chainsym", description="Distributed tracking controllers "
                                "for fleets of nonholonomic robots: spec -> SymPy -> CasADi -> C.",
                                formatter_class=_Formatter,
                                epilog="examples:\n  chainsym check specs/paper-unicycle.yaml\n"
                                       "  chainsym simulate specs/paper-unicycle.yaml --law "
                                       "adaptive\n  chainsym SUBCOMMAND --help")
    p.add_argument("--version", action="version", version=f"chainsym {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks (also accepted after "
                   "the sub-command)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    dbg = [_debug_parent()]
    spec_help = "the chainsym YAML spec"

    c = _sub(sub, "check", "validate a spec and run every derivation check",
             ["chainsym check specs/paper-unicycle.yaml"], dbg)
    c.add_argument("spec", help=spec_help)
    c.set_defaults(func=cmd_check)

    s = _sub(sub, "show", "print derived quantities (text, LaTeX or JSON)",
             ["chainsym show specs/paper-unicycle.yaml B_tilde",
              "chainsym show specs/chained4.yaml chi --format json",
              "chainsym show specs/chained4.yaml f --format json --srepr"], dbg)
    s.add_argument("spec", help=spec_help)
    s.add_argument("quantity", nargs="*", help="names of quantities (default: all)")
    s.add_argument("--format", choices=["text", "latex", "json"], default="text",
                   help="output format; json gives SymPy's str form, which sympify parses")
    s.add_argument("--srepr", action="store_true",
                   help="with --format json: SymPy's srepr instead of its str form")
    s.set_defaults(func=cmd_show)

    la = _sub(sub, "latex", "write a standalone LaTeX document of the derivation",
              ["chainsym latex specs/paper-unicycle.yaml -o paper.tex --pdf"], dbg)
    la.add_argument("spec", help=spec_help)
    la.add_argument("-o", "--output", required=True, help="FILE.tex to write (required)")
    la.add_argument("--pdf", action="store_true", help="also run pdflatex when present")
    la.set_defaults(func=cmd_latex)

    g = _sub(sub, "generate", "emit, compile and cache the controller code",
             ["chainsym generate specs/paper-unicycle.yaml",
              "chainsym generate specs/chained4.yaml --backend vm"], dbg)
    g.add_argument("spec", help=spec_help)
    g.add_argument("--force", action="store_true", help="rebuild even on a cache hit")
    g.add_argument("--backend", choices=["compiled", "vm"], default="compiled",
                   help="compiled C kernels, or CasADi's interpreter (no compiler needed)")
    g.add_argument("--fast-math", action="store_true", dest="fast_math", help=FAST_HELP)
    g.set_defaults(func=cmd_generate)

    ex = _sub(sub, "export", "write one robot's kinematic controller as a self-contained C "
              "folder (sources, header, Makefile, example, test vectors)",
              ["chainsym export specs/paper-unicycle.yaml --out export/paper",
               "make -C export/paper check"], dbg)
    ex.add_argument("spec", help=spec_help)
    ex.add_argument("--out", required=True, help="folder to write (new, or one chainsym "
                    "export wrote) (required)")
    ex.add_argument("--law", choices=["kinematic"], default="kinematic",
                    help="the law exported (the kinematic law core)")
    ex.set_defaults(func=cmd_export)

    pr = _sub(sub, "prune", "remove cache entries this chainsym can never use again",
              ["chainsym prune --dry-run", "chainsym prune --root /tmp/gen"], dbg)
    pr.add_argument("--root", help="cache root (default: $CHAINSYM_GENERATED or generated/)")
    pr.add_argument("--dry-run", action="store_true", dest="dry_run",
                    help="list what would be removed")
    pr.set_defaults(func=cmd_prune)

    d = _sub(sub, "doctor", "report the compiler and library versions", ["chainsym doctor"],
             dbg)
    d.set_defaults(func=cmd_doctor)

    sm = _sub(sub, "simulate", "simulate the team under one law",
              ["chainsym simulate specs/paper-unicycle.yaml",
               "chainsym simulate specs/paper-unicycle.yaml --law adaptive --t-final 5 "
               "--out results/ada",
               "chainsym simulate specs/chained4.yaml --dt 5e-4 --record-every 4 --no-plots"],
              dbg)
    sm.add_argument("spec", help=spec_help)
    sm.add_argument("--law", choices=LAWS, help="control law (default: the spec's "
                    "controller.law)")
    sm.add_argument("--t-final", type=float, dest="t_final", metavar="SECONDS",
                    help="length of the run in s (default: the spec's simulation.t_final)")
    sm.add_argument("--dt", type=float, metavar="SECONDS", help="fixed step in s; must divide "
                    "t_final (default: the spec's simulation.dt)")
    sm.add_argument("--record-every", type=int, dest="record_every", metavar="N",
                    help="record one sample every N steps (default: the spec's "
                         "simulation.record_every)")
    sm.add_argument("--out", help="results folder (default: results/<spec name>/<law>)")
    sm.add_argument("--backend", choices=["compiled", "vm"], default="compiled",
                    help="compiled C kernels, or CasADi's interpreter (much slower)")
    sm.add_argument("--threads", default="1",
                    help="OpenMP threads over agents, or auto (the usable cores); used from "
                         "256 agents on, with results identical to one thread")
    sm.add_argument("--fast-math", action="store_true", dest="fast_math", help=FAST_HELP)
    sm.add_argument("--no-plots", action="store_true", help="write no PNG plots")
    sm.add_argument("--check-dt", action="store_true", dest="check_dt",
                    help="run again at dt/2 (same recording times) and with the initial "
                         "state moved by one ulp: summary.json's dt_check holds the step "
                         "error estimate per agent and the rounding-sensitivity flag")
    sm.add_argument("--quiet", action="store_true", help="print only the last line")
    sm.set_defaults(func=cmd_simulate)

    add_sweep(sub, dbg)
    an = _sub(sub, "animate", "animate a results folder: robots as oriented glyphs, the "
              "leader, the graph's links, trails and the time",
              ["chainsym animate results/paper-unicycle/kinematic",
               "chainsym animate results/paper-unicycle/kinematic --out run.gif --fps 10 "
               "--trail 5"], dbg)
    an.add_argument("results", help="a results folder written by chainsym simulate")
    an.add_argument("--out", help="FILE.gif (Pillow) or FILE.mp4 (needs ffmpeg) (default: "
                    "RESULTS/animation.gif)")
    an.add_argument("--fps", type=int, default=15, help="frames per second of the animation")
    an.add_argument("--trail", type=float, default=3.0, metavar="SECONDS",
                    help="length of the trail behind each robot in s (0: none)")
    an.add_argument("--frames", type=int, default=150, metavar="N",
                    help="at most N frames, spread evenly over the recorded samples")
    an.add_argument("--size", type=float, nargs=2, default=[6.0, 6.0],
                    metavar=("W", "H"), help="figure size in inches (at 80 dpi)")
    an.set_defaults(func=cmd_animate)
    return p
