"""The argument parser of the chainsym command line: one sub-command per group module.

Every option shows its help and default (``--help`` of each sub-command, which also gives
examples); ``--debug`` is accepted before or after the sub-command."""

from __future__ import annotations

import argparse

from ..version import __version__
from ..artifacts.backends import NAMES as BACKEND_NAMES
from ..model.vocabulary import LAWS
from .build import cmd_doctor, cmd_export, cmd_generate, cmd_prune
from .cosim import add_parser as add_cosim
from .derivation import cmd_check, cmd_latex, cmd_show
from .run import cmd_animate, cmd_simulate
from .specs import cmd_examples, cmd_schema
from .sweep import add_parser as add_sweep

FAST_HELP = ("compile with -ffast-math: agent loops vectorised with the vector libm; results "
             "differ from the strict build in the last digits")


CACHE_HELP = ("cache: generated code is kept under $CHAINSYM_GENERATED, or ./generated of "
              "the current folder\nwhen it is unset (chainsym doctor shows where; chainsym "
              "prune cleans it).")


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


SPEC_HELP = ("the chainsym YAML spec: a file, or the name of a bundled spec (chainsym "
             "examples lists them)")

def _add_spec_commands(sub, dbg) -> None:
    """examples, schema, check, show, latex: the commands that read or explain a spec."""
    e = _sub(sub, "examples", "list the specs bundled with chainsym, or print or copy one",
             ["chainsym examples", "chainsym examples paper-unicycle",
              "chainsym examples paper-unicycle --out my-robot.yaml"], dbg)
    e.add_argument("name", nargs="?", metavar="NAME", help="a bundled spec to print (or copy "
                   "with --out)")
    e.add_argument("--out", metavar="FILE", help="write the spec to FILE (a new file, or into "
                   "a folder) instead of printing it")
    e.set_defaults(func=cmd_examples)

    js = _sub(sub, "schema", "print the JSON Schema (draft 2020-12) of the spec format, for "
              "editors and validators",
              ["chainsym schema --out chainsym-spec.schema.json",
               "then start a spec with: # yaml-language-server: "
               "$schema=chainsym-spec.schema.json"], dbg)
    js.add_argument("--out", metavar="FILE", help="write it to FILE (or into a folder) "
                    "instead of printing it")
    js.set_defaults(func=cmd_schema)

    c = _sub(sub, "check", "validate a spec and run every derivation check",
             ["chainsym check paper-unicycle"], dbg)
    c.add_argument("spec", help=SPEC_HELP)
    c.set_defaults(func=cmd_check)

    s = _sub(sub, "show", "print derived quantities (text, LaTeX or JSON)",
             ["chainsym show paper-unicycle B_tilde",
              "chainsym show chained4 chi --format json",
              "chainsym show chained4 f --format json --srepr"], dbg)
    s.add_argument("spec", help=SPEC_HELP)
    s.add_argument("quantity", nargs="*", help="names of quantities (default: all)")
    s.add_argument("--format", choices=["text", "latex", "json"], default="text",
                   help="output format; json gives SymPy's str form, which sympify parses")
    s.add_argument("--srepr", action="store_true",
                   help="with --format json: SymPy's srepr instead of its str form")
    s.set_defaults(func=cmd_show)

    la = _sub(sub, "latex", "write a standalone LaTeX document of the derivation",
              ["chainsym latex paper-unicycle -o paper.tex --pdf"], dbg)
    la.add_argument("spec", help=SPEC_HELP)
    la.add_argument("-o", "--output", required=True, help="FILE.tex to write (required)")
    la.add_argument("--pdf", action="store_true", help="also run pdflatex when present")
    la.set_defaults(func=cmd_latex)


def _add_build_commands(sub, dbg) -> None:
    """generate, export, prune, doctor: the commands about built code and the cache."""
    g = _sub(sub, "generate", "emit, compile and cache the controller code",
             ["chainsym generate paper-unicycle",
              "chainsym generate chained4 --backend vm"], dbg)
    g.add_argument("spec", help=SPEC_HELP)
    g.add_argument("--force", action="store_true", help="rebuild even on a cache hit")
    g.add_argument("--backend", choices=BACKEND_NAMES, default="compiled",
                   help="compiled C kernels, or CasADi's interpreter (no compiler needed)")
    g.add_argument("--fast-math", action="store_true", dest="fast_math", help=FAST_HELP)
    g.set_defaults(func=cmd_generate)

    ex = _sub(sub, "export", "write one robot's controller (any law) as a self-contained C "
              "folder: its control period in the robot's own terms (q, u measured, the "
              "neighbours' messages in, velocities or torques out), header, Makefile, test "
              "vectors",
              ["chainsym export paper-unicycle --law adaptive --out export/paper",
               "make -C export/paper check"], dbg)
    ex.add_argument("spec", help=SPEC_HELP)
    ex.add_argument("--out", required=True, help="folder to write (new, or one chainsym "
                    "export wrote) (required)")
    ex.add_argument("--law", choices=["kinematic", "adaptive", "robust"], default=None,
                    help="the law exported (default: the spec's controller.law)")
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


def _add_simulate(sub, dbg) -> None:
    """simulate: one run of the team under one law."""
    sm = _sub(sub, "simulate", "simulate the team under one law",
              ["chainsym simulate paper-unicycle",
               "chainsym simulate paper-unicycle --law adaptive --t-final 5 "
               "--out results/ada",
               "chainsym simulate chained4 --dt 5e-4 --record-every 4 --no-plots"],
              dbg)
    sm.add_argument("spec", help=SPEC_HELP)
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
    sm.add_argument("--backend", choices=BACKEND_NAMES, default="compiled",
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


def _add_animate(sub, dbg) -> None:
    """animate: a results folder as a GIF or MP4."""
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


def build_parser() -> argparse.ArgumentParser:
    """The whole command line: global options, then each group of sub-commands."""
    p = argparse.ArgumentParser(prog="chainsym", description="Distributed tracking controllers "
                                "for fleets of nonholonomic robots: spec -> SymPy -> CasADi -> C.",
                                formatter_class=_Formatter,
                                epilog="examples:\n  chainsym examples\n"
                                       "  chainsym check paper-unicycle\n"
                                       "  chainsym simulate paper-unicycle --law "
                                       "adaptive\n  chainsym SUBCOMMAND --help\n\n"
                                       "SPEC is a YAML file, or the name of a bundled spec "
                                       "(chainsym examples).\n" + CACHE_HELP)
    p.add_argument("--version", action="version", version=f"chainsym {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks (also accepted after "
                   "the sub-command)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    dbg = [_debug_parent()]

    _add_spec_commands(sub, dbg)
    _add_build_commands(sub, dbg)
    _add_simulate(sub, dbg)
    add_sweep(sub, dbg)
    add_cosim(sub, _sub, SPEC_HELP, dbg, LAWS)
    _add_animate(sub, dbg)
    return p
