"""The chainsym command line: a thin layer over the library.

Every error a user can cause is printed as one line naming the field and a fix, with a
distinct exit status (2 spec, 3 simulation, 4 build, 5 output; 130/143 on SIGINT/SIGTERM);
``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path

from . import __version__
from .errors import BuildError, ChainsymError, SpecError
from .model.vocabulary import LAWS, require_law


def _spec(path: str):
    from .specfile import load_spec
    if not os.path.exists(path):
        raise SpecError("SPEC", f"no such file: {path}", "give the path of a chainsym YAML spec")
    return load_spec(path)


def _table(rows: list[list[str]], header: list[str]) -> str:
    widths = [max(len(str(r[i])) for r in rows + [header]) for i in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*["-" * w for w in widths])]
    lines += [fmt.format(*[str(c) for c in r]) for r in rows]
    return "\n".join(lines)


# ---- check ------------------------------------------------------------------------------
def cmd_check(args) -> int:
    from .runtime.graph import build_csr
    from .derivation.derive import derive
    spec = _spec(args.spec)
    d = derive(spec)
    rows = [[c.name, "pass" if c.passed else "FAIL", c.figure] for c in d.checks]
    g = build_csr(spec.graph, spec.m)
    pinned = int((g.b > 0).sum())
    rows.append(["graph: every agent reachable from the leader", "pass",
                 f"{spec.m} agents, {g.n_edges} directed links, {pinned} hear the leader"])
    print(f"{spec.name}: form {spec.form}, n = {spec.n}, {spec.m} agents "
          f"(derivation {d.seconds:.2f} s)")
    print(_table(rows, ["check", "result", "figure"]))
    ok = d.passed
    print("all checks pass" if ok else "some checks FAIL")
    return 0 if ok else 2


# ---- show / latex -----------------------------------------------------------------------
def cmd_show(args) -> int:
    from .report.show import render
    from .derivation.derive import derive
    spec = _spec(args.spec)
    d = derive(spec, transversality=False)
    print(render(d.quantities(), args.quantity or None, args.format))
    return 0


def _spec_summary(spec) -> dict:
    return {
        "name": spec.name, "source": spec.source, "form": spec.form, "n": spec.n,
        "agents": spec.m, "law": spec.controller.law,
        "eps": sorted({tuple(a.eps) for a in spec.agents})[:4],
        "graph": f"{'directed' if spec.graph.directed else 'undirected'}, "
                 f"{len(spec.graph.edges)} edges, leader heard by {len(spec.graph.leader)}",
        "smoothing": f"decay {spec.controller.decay}, floor {spec.controller.floor}",
        "simulation": f"t_final {spec.simulation.t_final}, dt {spec.simulation.dt}",
        "hash": spec.hash[:16],
    }


def cmd_latex(args) -> int:
    from .report.latex import compile_pdf, latex_document
    from .derivation.derive import derive
    spec = _spec(args.spec)
    out = Path(args.output)
    _write_target(out)                  # refused before the derivation, not after it
    d = derive(spec)
    checks = [(c.name, c.passed, c.figure, c.detail) for c in d.checks]
    text = latex_document(f"chainsym derivation: {spec.name}", _spec_summary(spec),
                          d.quantities(), checks, list(d.errata))
    _atomic_write(out, text)
    print(f"wrote {out}")
    if args.pdf:
        pdf = compile_pdf(out)
        if pdf is None:
            print("pdflatex not found: no PDF made (install texlive-latex-base)")
        else:
            print(f"wrote {pdf}")
    return 0


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file renamed into place.

    Only a regular file is ever replaced, or a new one created. A symbolic link to a regular
    file is kept and its target is replaced (the link is the user's, the file is what -o
    names); a device, FIFO, socket, folder, or a link to one of them or to nothing, is
    refused with an OutputError and left as it was."""
    from .errors import OutputError
    target = _write_target(path)
    tmp = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        mode = target.stat().st_mode & 0o7777 if target.exists() else 0o644
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{_short(target.name)}.",
                                   suffix=".tmp")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, mode)
        os.replace(tmp, target)
        tmp = None
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}",
                          "choose a writable location with -o") from exc
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _write_target(path: Path) -> Path:
    """The file that writing ``path`` replaces (a link's target), or OutputError when that
    is not a regular file or a new one."""
    from .errors import OutputError
    target = path
    kind = _special_kind(path)
    if kind is None and path.is_symlink():
        target = Path(os.path.realpath(path))
        kind = _special_kind(target) if target.exists() else "a symbolic link to nothing"
    if kind is not None:
        raise OutputError(f"cannot write {path}: it is {kind}, not a regular file",
                          "give -o a new file or a regular file to replace")
    return target


def _special_kind(path: Path) -> str | None:
    """What stands at ``path`` when it is neither missing, a regular file nor a link."""
    import stat
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return None
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return None


def _short(name: str, keep: int = 200) -> str:
    """``name``, or for a long one its start and a hash (temporary names fit NAME_MAX)."""
    import hashlib
    if len(name.encode()) <= keep:
        return name
    return name.encode()[:180].decode(errors="ignore") + "~" + \
        hashlib.sha256(name.encode()).hexdigest()[:16]


# ---- generate / doctor ------------------------------------------------------------------
def _generate(spec, backend: str, force: bool = False, fast_math: bool = False):
    """The artifact; when a cached entry had to be rebuilt because it no longer loaded,
    a warning on stderr says so."""
    from .artifacts.cache import generate
    if fast_math and backend != "compiled":
        raise BuildError("--fast-math applies to the compiled backend only",
                         "drop --fast-math or use --backend compiled")
    try:
        art = generate(spec, backend=backend, force=force, fast_math=fast_math)
    except BuildError as exc:
        if backend == "compiled" and "no C compiler" in exc.message:
            raise BuildError(exc.message, "install a C compiler, or pass --backend vm to use "
                             "CasADi's interpreter (much slower)") from exc
        raise
    if art.note:
        print(f"warning: {art.note}", file=sys.stderr)
    return art


def cmd_generate(args) -> int:
    spec = _spec(args.spec)
    t0 = time.perf_counter()
    art = _generate(spec, args.backend, args.force, args.fast_math)
    wall = time.perf_counter() - t0
    man = art.manifest
    print(f"{spec.name}: {'cache hit' if art.hit else 'built'} in {wall:.2f} s, "
          f"backend {man.backend}")
    print(f"hash      {man.key[:12]}  (model {man.model_hash[:12]})")
    print(f"artifact  {art.path}")
    rows = []
    for name, info in man.functions.items():
        ins = ", ".join(f"{i.name}[{i.size}]" for i in info.inputs)
        outs = ", ".join(f"{o.name}[{o.size}]" for o in info.outputs)
        rows.append([name, info.ops, ins, outs])
    print(_table(rows, ["function", "ops", "inputs", "outputs"]))
    t = man.times
    print(f"times     derive {t['derive_s']:.2f} s, emit {t['emit_s']:.2f} s, codegen "
          f"{t['codegen_s']:.2f} s, compile {t['compile_s']:.2f} s (at build)")
    return 0


def _doctor_import(name: str) -> tuple[str, bool]:
    """'<name> <version>' for an importable library, else a MISSING or BROKEN report."""
    import importlib
    from .artifacts.cache import brief
    try:
        mod = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name == name:
            return f"{name} MISSING (fix: pip install {name})", False
        return f"{name} BROKEN: {type(exc).__name__}: {brief(exc)}", False
    except Exception as exc:       # a broken or shadowed install raises anything
        return (f"{name} BROKEN: {type(exc).__name__}: {brief(exc)} (fix: reinstall it, or "
                f"remove what shadows it on PYTHONPATH)"), False
    return f"{name} {getattr(mod, '__version__', 'unknown version')}", True


def cmd_doctor(args) -> int:
    """Report the environment item by item; every missing or broken item is reported (no
    item stops the others) and makes the exit status 4."""
    import platform
    from .artifacts.compiler import STRICT_FLAGS, compile_shared, find_compiler, vector_libm
    ok = True
    print(f"chainsym {__version__}, Python {platform.python_version()} on {platform.machine()}")
    reports = []
    for name in ("sympy", "casadi", "numpy", "scipy", "matplotlib"):
        text, good = _doctor_import(name)
        ok &= good
        reports.append(text)
    if all("MISSING" not in r and "BROKEN" not in r for r in reports):
        print(", ".join(reports))
    else:
        for r in reports:
            print(f"library:  {r}")
    try:
        comp = find_compiler()
    except BuildError as exc:
        print(f"compiler: MISSING: {exc}")
        comp, ok = None, False
    if comp is not None:
        print(f"compiler: {comp.path}: {comp.version}")
        print(f"target:   -march=native resolves to {comp.target}; OpenMP "
              f"{'available' if comp.openmp else 'not available'}")
        try:
            with tempfile.TemporaryDirectory() as tmp:
                src = Path(tmp) / "probe.c"
                src.write_text("#include <math.h>\n"
                               "double chainsym_probe(double x){return sin(x);}\n")
                secs = compile_shared(comp, [str(src)], str(Path(tmp) / "probe.so"),
                                      STRICT_FLAGS)
            print(f"test compile: ok ({secs:.2f} s, flags {' '.join(STRICT_FLAGS)})")
        except (BuildError, OSError) as exc:
            message = exc.message if isinstance(exc, BuildError) else str(exc)
            print(f"test compile: BROKEN: {' '.join(message.split())}")
            ok = False
        else:
            vec = vector_libm(comp)
            print("vector libm: " + (f"yes ({vec}): --fast-math builds vectorise across "
                                     "agents" if vec else "no: --fast-math builds stay scalar"))
    print(f"cores:    {len(os.sched_getaffinity(0))} usable (--threads; used from 256 agents)")
    if not ok:
        print("some items are MISSING or BROKEN (see above)")
    return 0 if ok else 4


def cmd_prune(args) -> int:
    """Remove what this chainsym can never use; with --dry-run also list what is kept
    because it is not chainsym's."""
    from .artifacts.cache import default_root, prune
    root = Path(args.root) if args.root else default_root()
    kept: list = []
    removed = prune(root, dry_run=args.dry_run, kept=kept)
    verb = "would remove" if args.dry_run else "removed"
    for p in removed:
        print(f"{verb} {p.path} ({p.bytes / 1e6:.1f} MB): {p.reason}")
    if args.dry_run:
        for path, why in kept:
            print(f"kept {path}: {why}")
    total = sum(p.bytes for p in removed)
    print(f"{root}: {verb} {len(removed)} entr{'y' if len(removed) == 1 else 'ies'}, "
          f"{total / 1e6:.1f} MB" + (f"; {len(kept)} other item(s) kept, not chainsym's"
                                     if kept else ""))
    return 0


# ---- simulate ---------------------------------------------------------------------------
def _overrides(spec, args):
    """The spec with --t-final, --dt and --record-every applied, held to the spec's own
    limits (steps, recorded memory): a SpecError names the flag."""
    from .model.limits import check_run_size
    flags = {"t_final": "--t-final", "dt": "--dt", "record_every": "--record-every"}
    changes = {}
    for key in ("t_final", "dt"):
        val = getattr(args, key)
        if val is not None:
            if not math.isfinite(val) or val <= 0:
                raise SpecError(flags[key], f"must be a positive number, got {val}",
                                "give e.g. --dt 1e-3")
            changes[key] = val
    if args.record_every is not None:
        if args.record_every < 1:
            raise SpecError("--record-every", "must be a whole number >= 1", "give e.g. 10")
        changes["record_every"] = args.record_every
    if not changes:
        return spec
    sim = spec.simulation
    t_final = changes.get("t_final", sim.t_final)
    dt = changes.get("dt", sim.dt)
    record_every = changes.get("record_every", sim.record_every)
    steps_flag = flags["t_final"] if "t_final" in changes else flags["dt"]
    if dt > t_final:
        raise SpecError("--dt" if "dt" in changes else "--t-final",
                        "the step is longer than the run", "give a smaller --dt")
    check_run_size(t_final, dt, record_every, spec.model, spec.m,
                   paths={"steps": steps_flag,
                          "record_every": flags["record_every"] if "record_every" in changes
                          else steps_flag})
    return spec.with_simulation(**changes)


def _threads(text: str) -> int:
    from .runtime.simulate import THREADS_PER_CORE, max_threads
    if text == "auto":
        return max(1, len(os.sched_getaffinity(0)))
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise SpecError("--threads", f"must be a whole number >= 1 or auto, got '{text}'",
                        "give e.g. --threads 2 or --threads auto")
    if n > max_threads():
        raise SpecError("--threads", f"at most {max_threads()} (the usable cores times "
                        f"{THREADS_PER_CORE}), got {n}", "give --threads auto for one thread "
                        "per usable core")
    return n


def cmd_simulate(args) -> int:
    from .errors import Interruption
    from .report.results import check_destination, write_results
    from .runtime.signals import SignalLatch
    from .runtime.simulate import simulate
    spec = _spec(args.spec)
    law = args.law or spec.controller.law
    require_law(spec.form, law, "--law")
    spec = _overrides(spec, args)
    threads = _threads(args.threads)
    out_dir = Path(args.out) if args.out else Path("results") / spec.name / law
    check_destination(out_dir)          # refused before the run, not after it
    art = _generate(spec, args.backend, fast_math=args.fast_math)
    if not args.quiet:
        print(f"{spec.name}: {law} law, {spec.m} agents, n = {spec.n}, "
              f"{spec.simulation.steps} steps of {spec.simulation.dt:g} s, backend "
              f"{art.backend} ({'cache hit' if art.hit else 'built'}: {art.path})")
    # SIGINT and SIGTERM are acted on between engine calls during the run, and held from
    # its end until the results are in place (then: exit 130/143, the results kept)
    with SignalLatch() as latch:
        res = simulate(spec, law, artifact=art, threads=threads, quiet=args.quiet)
        for w in res.warnings:
            print(f"warning: {w}", file=sys.stderr)
        plots = None
        if not args.no_plots and res.data["t"].size > 1:
            from .report.plots import write_plots
            names = [a.name for a in spec.agents]
            plots = lambda d: write_plots(res.data, res.summary, d, names, law,  # noqa: E731
                                          spec.form)
        write_results(out_dir, res.data, res.summary, plots)
        late = latch.take()
    s = res.summary
    if not args.quiet:
        rows = [[a["name"], f"{a['final_x_error']:.3e}", f"{a['final_z_error']:.3e}",
                 f"{a['peak_input']:.3g}"] for a in s["agents"][:20]]
        if rows:
            print(_table(rows, ["agent", "final |x - x_d|", "final |z - x_d|", "peak |input|"]))
        if len(s["agents"]) > 20:
            print(f"... {len(s['agents']) - 20} more agents in summary.json")
    print(f"{'complete' if res.complete else 'INCOMPLETE'}: t = {s['t_reached']:g} s, "
          f"{s['steps']} steps in {s['wall_time_s']:.2f} s; results in {out_dir}")
    if not res.complete:
        status = 3
        if res.reason and "SIGINT" in res.reason:
            status = 130
        elif res.reason and "SIGTERM" in res.reason:
            status = 143
        raise _Stop(status, f"simulation stopped: {res.reason}; partial results saved in "
                    f"{out_dir} (summary.json says complete: false)",
                    _divergence_hint(res, law, spec.simulation.dt) if status == 3 else None)
    if late:
        # the signal came in the run's last engine call or while its results were written
        raise Interruption(late, f"{late} arrived at the end of the run; the complete "
                           f"results were saved in {out_dir} first")
    return 0


def _divergence_hint(res, law: str, dt: float) -> str:
    """What to try after a non-finite state: a smaller step, more smoothing, and for the
    dynamic laws an invertible B~ and M~."""
    import re
    st = res.stiffness
    suggested = [st.suggested_dt] if st is not None and not st.ok else []
    for w in res.warnings:          # every warning's own "try --dt X"
        suggested += [float(v) for v in re.findall(r"try --dt ([0-9][0-9.e+-]*)", w)
                      if _is_float(v)]
    suggested = [v for v in suggested if 0 < v < dt]
    if suggested:
        text = f"try --dt {min(suggested):.2g} (the stiffness estimate)"
    else:
        text = f"try a smaller --dt (e.g. {dt / 4:.2g})"
    text += " or a larger controller.smoothing.floor"
    if law != "kinematic":
        text += (f"; the {law} law also needs B~ and M~ to stay invertible along the path "
                 "(`chainsym check SPEC` shows min |det B~| and |det M~|)")
    return text


def _is_float(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


class _Stop(ChainsymError):
    def __init__(self, status: int, message: str, hint: str | None = None):
        super().__init__(message, hint)
        self.exit_status = status
        self.kind = "simulation error" if status == 3 else "interrupted"


# ---- entry point ------------------------------------------------------------------------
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
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ChainsymError as exc:
        if args.debug:
            traceback.print_exc()
        shown: ChainsymError = exc
        if isinstance(exc, BuildError) and exc.source_dir:
            # one line: the failure, where the source is kept, and what to do
            hint = exc.hint or ""
            if not args.debug:
                hint = "run with --debug for the command and the compiler output" + \
                    ("; " + hint if hint else "")
            shown = BuildError(f"{exc.message}; source kept in {exc.source_dir}", hint)
        print(f"chainsym: {exc.kind}: {shown}", file=sys.stderr)
        if args.debug and isinstance(exc, BuildError) and exc.details():
            print(exc.details(), file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("chainsym: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:                 # e.g. `chainsym show ... | head`
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except Exception as exc:  # an internal error: short message, traceback with --debug
        if args.debug:
            traceback.print_exc()
        print(f"chainsym: internal error: {type(exc).__name__}: {exc} (run with --debug for "
              "the traceback and report it)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
