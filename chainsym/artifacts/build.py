"""One build, in a temporary folder: derive, emit, then compile or serialise.

The emitted functions are exported under the key's prefix (``cs<key10>_``) and written by
the backend (artifacts.backends: compiled into one shared library, or serialised for
CasADi's interpreter). The manifest, written last, records every file's
checksum.
"""

from __future__ import annotations

import time
from pathlib import Path

import sympy as sp

from ..model.spec import Spec
from .compiler import Compiler
from .keys import builder, versions
from .manifest import (FORMAT, CheckInfo, CompilerInfo, FunctionInfo, Manifest, Port,
                       file_sha256, write)
from .backends import backend as backend_of
from .names import CHECKS_FILE
from .verify import import_casadi


def _rename(f, name: str):
    """The exported, prefixed function, with common subexpressions merged: the emitted
    expressions are built piecewise, so the same sin(theta) can appear as separate nodes."""
    ca = import_casadi()
    ins = f.sx_in()
    return ca.Function(name, ins, ca.cse(f.call(ins)), f.name_in(), f.name_out())


#: CasADi operation names by class, for the operation counts of the manifest
_OP_CLASSES = {"add": ("ADD", "SUB", "NEG"), "mul": ("MUL", "SQ", "TWICE"),
               "div": ("DIV", "INV"),
               "libm": ("SIN", "COS", "TAN", "SQRT", "EXP", "LOG", "POW", "CONSTPOW", "ATAN2",
                        "ASIN", "ACOS", "ATAN", "SINH", "COSH", "TANH", "ASINH", "ACOSH",
                        "ATANH", "ERF", "HYPOT", "FMOD", "EXPM1", "LOG1P", "ERFINV")}
_FREE_OPS = ("ASSIGN", "CONST", "INPUT", "OUTPUT", "PARAMETER")


def op_counts(f) -> dict[str, int] | None:
    """Operations of one call of the SX function ``f`` by class: add (+, -, negation), mul
    (*, squares), div (/, 1/x), libm (sin, cos, sqrt, pow, ...) and other (comparisons,
    fabs, fmin, ...); None for a function without an instruction list."""
    ca = import_casadi()
    code = {getattr(ca, f"OP_{name}"): cls for cls, names in _OP_CLASSES.items()
            for name in names if hasattr(ca, f"OP_{name}")}
    free = {getattr(ca, f"OP_{name}") for name in _FREE_OPS}
    out = {"add": 0, "mul": 0, "div": 0, "libm": 0, "other": 0}
    try:
        for k in range(f.n_instructions()):
            op = f.instruction_id(k)
            if op not in free:
                out[code.get(op, "other")] += 1
    except (RuntimeError, NotImplementedError, AttributeError):
        return None
    return out


def _describe(f, symbol: str) -> FunctionInfo:
    return FunctionInfo(
        symbol,
        tuple(Port(f.name_in(i), int(f.numel_in(i))) for i in range(f.n_in())),
        tuple(Port(f.name_out(i), int(f.numel_out(i))) for i in range(f.n_out())),
        int(f.n_instructions()), op_counts(f))


def chained_record(ct) -> dict | None:
    """The manifest's record of the chained transform (None for form B)."""
    if ct is None:
        return None
    rec = {"origin": ct.origin, "state": [str(e) for e in ct.state_map],
           "input": [str(e) for e in sp.Matrix(ct.S) * sp.Matrix(ct.u)]}
    f = ct.found
    if f is not None:
        rec.update(generator=f.generator, h1=str(f.h1), h2=str(f.h2), growth=list(f.growth),
                   search_s=round(float(f.seconds), 3))
    return rec


def derive(spec: Spec):
    """The derivation, refusing a non-transverse f; returns (derivation, seconds)."""
    from ..derivation.derive import derive, require_transverse
    t0 = time.perf_counter()
    d = derive(spec)
    require_transverse(d)
    return d, time.perf_counter() - t0


def build(spec: Spec, backend: str, comp: Compiler | None, flags, key: str, tmp: Path,
          derived=None) -> Manifest:
    """Build ``spec``'s artifact for ``key`` into the folder ``tmp`` and write its manifest
    there (last); ``derived`` is a (derivation, seconds) already made by ``derive``."""
    from ..codegen.functions import emit
    d, seconds = derived if derived is not None else derive(spec)
    times: dict[str, float] = {"derive_s": seconds}
    t0 = time.perf_counter()
    em = emit(d)
    times["emit_s"] = time.perf_counter() - t0
    prefix = f"cs{key[:10]}_"
    fns = {name: _rename(f, prefix + name) for name, f in em.functions.items()}
    written, kernels = backend_of(backend).write(spec, em, fns, prefix, key, tmp, comp,
                                                 flags, times)
    artifacts: list[str] = list(written)
    # the closed-loop functions of the stiffness checks: evaluated at recorded samples only,
    # in CasADi's interpreter for either backend (so the compiled library is unchanged)
    ca = import_casadi()
    ser = ca.FileSerializer(str(tmp / CHECKS_FILE))
    for law in sorted(em.checks):
        ser.pack(em.checks[law])
    del ser
    artifacts.append(CHECKS_FILE)
    manifest = Manifest(
        format=FORMAT, key=key, spec_name=spec.name, model_hash=spec.model_hash(),
        backend=backend, builder=builder(),
        versions={**versions(), "compiler": comp.version if comp else None},
        compiler=CompilerInfo(comp.path, comp.target, comp.openmp) if comp else None,
        flags=tuple(flags), prefix=prefix, function_order=tuple(sorted(fns)),
        functions={name: _describe(fns[name], prefix + name) for name in sorted(fns)},
        layouts=dict(em.layouts), stages={law: dict(s) for law, s in em.stage_names.items()},
        kernels=kernels, times=times,
        checks=tuple(CheckInfo(c.name, bool(c.passed), c.figure) for c in d.checks),
        artifacts={name: file_sha256(tmp / name) for name in artifacts},
        chained=chained_record(d.chained),
    ).signed()
    write(tmp, manifest)
    return manifest
