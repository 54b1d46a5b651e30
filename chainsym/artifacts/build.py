"""One build, in a temporary folder: derive, emit, then compile or serialise.

The emitted functions are exported under the key's prefix (``cs<key10>_``) and written by
the backend (artifacts.backends: compiled into one shared library, or serialised for
CasADi's interpreter). The manifest, written last, records every file's
checksum.
"""

from __future__ import annotations

import time
from pathlib import Path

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


def _describe(f, symbol: str) -> FunctionInfo:
    return FunctionInfo(
        symbol,
        tuple(Port(f.name_in(i), int(f.numel_in(i))) for i in range(f.n_in())),
        tuple(Port(f.name_out(i), int(f.numel_out(i))) for i in range(f.n_out())),
        int(f.n_instructions()))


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
    ).signed()
    write(tmp, manifest)
    return manifest
