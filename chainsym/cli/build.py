"""``chainsym generate``, ``doctor`` and ``prune``: the generated code, the environment
that builds it, and the cache that keeps it."""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from ..version import __version__
from ..errors import BuildError
from .common import load, table


def build_artifact(spec, backend: str, force: bool = False, fast_math: bool = False):
    """The artifact; when a cached entry had to be rebuilt because it no longer loaded,
    a warning on stderr says so."""
    from ..artifacts.backends import backend as backend_of
    from ..pipeline import build
    kind = backend_of(backend, fast_math)
    try:
        art = build(spec, backend=kind, force=force, fast_math=fast_math)
    except BuildError as exc:
        if kind.fallback_hint and "no C compiler" in exc.message:
            raise BuildError(exc.message, kind.fallback_hint) from exc
        raise
    if art.note:
        print(f"warning: {art.note}", file=sys.stderr)
    return art


def cmd_generate(args) -> int:
    from ..artifacts.documents import reading, recalled
    t0 = time.perf_counter()
    art = None if args.force else recalled(args.spec, args.backend, args.fast_math)
    if art is None:
        with reading(args.spec) as doc:
            doc.spec = load(args.spec)
        t0 = time.perf_counter()
        art = build_artifact(doc.spec, args.backend, args.force, args.fast_math)
        doc.remember(art)
    wall = time.perf_counter() - t0
    man = art.manifest
    print(f"{man.spec_name}: {'cache hit' if art.hit else 'built'} in {wall:.2f} s, "
          f"backend {man.backend}")
    print(f"hash      {man.key[:12]}  (model {man.model_hash[:12]})")
    print(f"artifact  {art.path}")
    rows = []
    for name, info in man.functions.items():
        ins = ", ".join(f"{i.name}[{i.size}]" for i in info.inputs)
        outs = ", ".join(f"{o.name}[{o.size}]" for o in info.outputs)
        c = info.counts or {}
        rows.append([name, info.ops, *(c.get(k, "-") for k in ("add", "mul", "div", "libm")),
                     ins, outs])
    print(table(rows, ["function", "ops", "add", "mul", "div", "libm", "inputs", "outputs"]))
    print("(ops: CasADi instructions of one call, inputs and constants included; add, mul, "
          "div, libm: its arithmetic by class, per call of the function)")
    t = man.times
    print(f"times     derive {t['derive_s']:.2f} s, emit {t['emit_s']:.2f} s, codegen "
          f"{t['codegen_s']:.2f} s, compile {t['compile_s']:.2f} s (at build)")
    return 0


def _doctor_import(name: str) -> tuple[str, bool]:
    """'<name> <version>' for an importable library, else a MISSING or BROKEN report."""
    import importlib
    from ..artifacts.verify import brief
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
    from ..artifacts.compiler import STRICT_FLAGS, compile_shared, find_compiler, vector_libm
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
    from ..artifacts.names import default_root
    from ..specfile.bundled import bundled, bundled_dir
    root = default_root()
    origin = ("$CHAINSYM_GENERATED" if os.environ.get("CHAINSYM_GENERATED") else
              "./generated of the current folder; set CHAINSYM_GENERATED to move it")
    print(f"cache:    {root.resolve()} ({origin})")
    specs = bundled()
    if specs:
        print(f"specs:    {len(specs)} bundled in {bundled_dir()} (chainsym examples)")
    else:
        print("specs:    MISSING: no bundled specs (fix: reinstall chainsym)")
        ok = False
    print(f"cores:    {len(os.sched_getaffinity(0))} usable (--threads; used from 256 agents)")
    if not ok:
        print("some items are MISSING or BROKEN (see above)")
    return 0 if ok else 4


def cmd_prune(args) -> int:
    """Remove what this chainsym can never use; with --dry-run also list what is kept
    because it is not chainsym's."""
    from ..artifacts.names import default_root
    from ..artifacts.prune import prune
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


def cmd_export(args) -> int:
    """Write one robot's controller under --law as a self-contained C folder (--out)."""
    from ..export import check_export_destination, export
    spec = load(args.spec)
    out = Path(args.out)
    check_export_destination(out)       # refused before the derivation, not after it
    r = export(spec, out, law=args.law)
    print(f"wrote {out}: the {r['law']} controller {r['name']}_step ({len(r['files'])} "
          f"files, {r['vectors']} test vectors); build and check with: make -C {out} check")
    return 0
