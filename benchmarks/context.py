"""What every part shares: the machine's description, and the run context (chainsym's
artifacts built through the public API, the hand-C libraries, the fixed delta) that makes
specs, engines and the comparators for a part."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np

from . import cases, handc, npkin
from .timing import log

HERE = Path(__file__).resolve().parent


def machine_info() -> dict:
    import casadi
    import scipy
    import sympy
    import chainsym
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    flags = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                f = line.split(":", 1)[1].split()
                flags = " ".join(x for x in ("avx2", "fma", "avx512f") if x in f)
                break
    except OSError:
        pass
    from chainsym.artifacts.compiler import find_compiler
    comp = find_compiler()
    return {
        "nproc": os.cpu_count(),
        "cpu_model": cpu,
        "cpu_simd": flags,
        "compiler": handc.compiler_version(),
        "compiler_target": comp.target,
        "openmp": comp.openmp,
        "python": platform.python_version(),
        "numpy": np.__version__, "scipy": scipy.__version__, "casadi": casadi.__version__,
        "sympy": sympy.__version__, "chainsym": chainsym.__version__,
        "platform": platform.platform(),
        "loadavg_start": os.getloadavg(),
    }


class Ctx:
    """Artifacts, hand-C libraries and the fixed delta shared by every part."""

    def __init__(self, args):
        from chainsym.pipeline import build
        self.args = args
        self.root = cases.cache_root(args.root)
        self._extra = {}
        spec10 = cases.make_spec(10, t_final=1.0, record_every=1000)
        self.gen_times = {}
        t0 = time.perf_counter()
        self.art = build(spec10, root=self.root)
        self.gen_times["compiled"] = (time.perf_counter() - t0, self.art.hit)
        t0 = time.perf_counter()
        self.art_fast = build(spec10, root=self.root, fast_math=True)
        self.gen_times["compiled_fast"] = (time.perf_counter() - t0, self.art_fast.hit)
        t0 = time.perf_counter()
        self.art_vm = build(spec10, root=self.root, backend="vm")
        self.gen_times["vm"] = (time.perf_counter() - t0, self.art_vm.hit)
        self.delta = cases.leader_delta(self.art)
        self.build_dir = HERE / ".build"
        self.libs, self.lib_cmds = {}, {}
        for v in handc.VARIANTS:
            lib, _, cmd = handc.build(v, self.build_dir)
            self.libs[v], self.lib_cmds[v] = lib, " ".join(cmd)
        self.libmvec = handc.uses_libmvec(self.libs["simd"])
        if not self.libmvec:
            log("WARNING: the simd hand-C build does not call libmvec (_ZGV* symbols)")

    def spec(self, m, law="kinematic", graph=None, t_final=1.0, record_every=1000,
             boundary_layer=None, box=None):
        d = cases.team_dict(m, graph=graph or self.args.graph, law=law, delta=self.delta,
                            t_final=t_final, record_every=record_every)
        if law != "kinematic":
            # the adaptive law diverges within ~10 steps from the +-2 m box (docs/math.md, section 12:
            # Gamma against a fast transient); the dynamic laws start from a +-1 m box
            d["team"]["initial"]["box"] = [[-1, 1], [-1, 1], [-0.5, 0.5]]
        if box is not None:
            d["team"]["initial"]["box"] = [list(map(float, b)) for b in box]
        if boundary_layer:
            d["controller"]["boundary_layer"] = float(boundary_layer)
        return cases.spec_of(d)

    def wants(self, part: str) -> bool:
        """True when the run measures ``part`` (every part without --only)."""
        only = self.args.only
        return only is None or part in only.split(",")

    # ---- the car-like robot (part car): its artifacts and delta on first use

    def car_artifact(self, fast=False):
        from chainsym.pipeline import build
        key = ("car", fast)
        if key not in self._extra:
            t0 = time.perf_counter()
            self._extra[key] = build(cases.spec_of(cases.car_dict(10)), root=self.root,
                                     fast_math=fast)
            self.gen_times[f"car{'_fast' if fast else ''}"] = (
                time.perf_counter() - t0, self._extra[key].hit)
        return self._extra[key]

    @property
    def car_delta(self) -> np.ndarray:
        """delta: auto of the car's leader over its spec's own run (t in [0, 5]) at the
        benchmark's dt, computed once by chainsym and then given explicitly."""
        if "car_delta" not in self._extra:
            from chainsym.runtime.simulate import globals_vector, leader_velocity_bound
            spec = cases.spec_of(cases.car_dict(10, t_final=5.0))
            art = self.car_artifact()
            L = cases.layout(art, "kinematic")
            self._extra["car_delta"] = leader_velocity_bound(
                art, "kinematic", L, spec, int(round(5.0 / 1e-3)), 1e-3,
                globals_vector(spec, L))
        return self._extra["car_delta"]

    def car_spec(self, m, graph=None):
        return cases.spec_of(cases.car_dict(m, graph=graph or self.args.graph,
                                            delta=self.car_delta))

    def car_engine(self, spec, fast=False, threads=1):
        return cases.EngineImpl(cases.ChainsymRun(spec, self.car_artifact(fast), "kinematic",
                                                  self.car_delta, threads=threads))

    def car_hand(self, case, variant, dt=1e-3):
        return cases.HandImpl(handc.CarHandC(self.libs[variant], case, dt))

    def artifact(self, spec, backend="compiled", fast=False):
        """The artifact of spec: the set-up's (one for every m), or for a spec with a
        boundary layer (other kernels: sat instead of sign) one built on first use."""
        if backend == "vm":
            return self.art_vm
        if not spec.controller.boundary_layer:
            return self.art_fast if fast else self.art
        from chainsym.pipeline import build
        key = ("bl", spec.controller.boundary_layer, fast)
        if key not in self._extra:
            t0 = time.perf_counter()
            self._extra[key] = build(spec, root=self.root, fast_math=fast)
            self.gen_times[f"boundary_layer{'_fast' if fast else ''}"] = (
                time.perf_counter() - t0, self._extra[key].hit)
        return self._extra[key]

    def engine(self, spec, law="kinematic", backend="compiled", threads=1, fast=False):
        art = self.artifact(spec, backend, fast)
        return cases.EngineImpl(cases.ChainsymRun(spec, art, law, self.delta, threads=threads),
                                full=law != "kinematic")

    def dyn_hand(self, case, variant, dt=1e-3, match=True):
        """The hand C of a dynamic law (handc/dynamic.c), its initial velocities matched
        by its own kinematic law when the spec says so."""
        h = handc.DynHandC(self.libs[variant], case, dt)
        if match and case.matched:
            h.match(0)
        return cases.HandImpl(h)

    def hand(self, case, variant="scalar", threads=1, dt=1e-3):
        return cases.HandImpl(handc.HandC(self.libs[variant], case, dt, threads=threads))

    def numpy(self, case, dt=1e-3):
        return cases.NumpyImpl(npkin.NumpyKinematic(case), dt)

