"""The hot loop's kernels (codegen/kernel.py, codegen/cprint.py, codegen/c/driver.c).

* the split stage functions (hoist, pre, mid, post) recompose to the stage functions they
  were cut from, for every law of n = 3 (form A) and n = 4 (form B);
* every CasADi operation the kernel emitter writes as C gives CasADi's value (a compiled
  harness against the interpreter);
* the driver's threaded path gives the serial path's numbers, stops at the same step on a
  non-finite state, and the -ffast-math (vectorised) build stays within 1e-9 of the strict.
"""

from __future__ import annotations

import ctypes as C
import shutil
import subprocess
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
import yaml

from chainsym.codegen.cprint import c_body
from chainsym.codegen.kernel import AGENT_INPUTS, KernelError, plan
from chainsym.runtime.simulate import simulate
from chainsym.specfile import load_spec_text
from conftest import PAPER

RNG = np.random.default_rng(7)


@pytest.fixture(scope="module")
def emitted(paper_spec, chained4_spec):
    from chainsym.codegen.functions import emit
    from chainsym.derivation.derive import derive
    return {"paper": emit(derive(paper_spec)), "chained4": emit(derive(chained4_spec))}


def _random_inputs(f: ca.Function) -> list[np.ndarray]:
    return [RNG.uniform(-1.5, 1.5, f.size_in(i)) for i in range(f.n_in())]


@pytest.mark.parametrize("which", ["paper", "chained4"])
def test_split_stages_recompose_to_the_stage_functions(emitted, which):
    em = emitted[which]
    for law, names in em.stage_names.items():
        fs = {k: em.functions[v] for k, v in names.items()}
        p = plan({k: v for k, v in fs.items() if k != "gam"}, law)
        assert p.nh >= 1                           # e^{-c t} + floor at least
        if which == "paper" and law == "kinematic":
            # the hand-written C's operation counts: pre 2 sin + 2 cos (cached for mid, k1),
            # mid 3 sqrt and 3 divisions (Delta); 1/eps and -2/eps^2 are derived constants
            def count(f, ops):
                return sum(f.instruction_id(k) in ops for k in range(f.n_instructions()))
            assert count(p.pre, {ca.OP_SIN, ca.OP_COS}) == 4 and p.nk1 == 4
            assert count(p.mid, {ca.OP_SIN, ca.OP_COS}) == 0
            assert count(p.mid, {ca.OP_SQRT}) == 3 and count(p.mid, {ca.OP_DIV}) == 3
            assert count(p.pre, {ca.OP_DIV}) == 0 and p.nq == 2
        for _ in range(32):
            s, e, ed, t, c, g = _random_inputs(fs["pre"])
            c = np.abs(c) + 0.2                    # parameters and eps positive
            t, g = np.abs(t), np.abs(g) + 0.05     # decay, floor, delta positive
            h = np.asarray(p.hoist(t, g)).ravel()
            base = [s, e, ed, t, c, g, h, np.zeros(p.nk1), np.zeros(p.nk2), np.zeros(p.nq)]
            base[9] = np.asarray(p.const(*base)).ravel()         # derived constants
            z, k1 = (np.asarray(v).ravel() for v in p.pre(*base))
            np.testing.assert_allclose(z, np.asarray(fs["pre"](s, e, ed, t, c, g)).ravel(),
                                       rtol=1e-13, atol=1e-13)
            base[7] = k1
            if p.post is None:
                got = np.asarray(p.mid(*base)).ravel()
                want = np.asarray(fs["mid"](s, e, ed, t, c, g)).ravel()
            else:
                zd, k2 = (np.asarray(v).ravel() for v in p.mid(*base))
                np.testing.assert_allclose(zd, np.asarray(fs["mid"](s, e, ed, t, c, g)).ravel(),
                                           rtol=1e-12, atol=1e-12)
                base[8] = k2
                got = np.asarray(p.post(*base)).ravel()
                want = np.asarray(fs["post"](s, e, ed, t, c, g)).ravel()
            assert np.all(np.isfinite(want))
            scale = max(1.0, float(np.max(np.abs(want))))
            assert np.max(np.abs(got - want)) <= 1e-12 * scale, law
        # each kernel reads only what exists at its point of the stage
        for f, late in ((p.const, ("s", "e", "ed", "t", "h", "k1", "k2", "q")),
                        (p.pre, ("e", "ed", "k1", "k2")), (p.mid, ("ed", "k2"))):
            outs = ca.vertcat(*[ca.vec(o) for o in f.call(f.sx_in())])
            for name in late:
                i = AGENT_INPUTS.index(name)
                assert not f.numel_in(i) or not ca.depends_on(outs, f.sx_in(i)), (law, name)


def _compile_harness(f: ca.Function, tmp_path) -> C.CDLL:
    lines = ["#include <math.h>", "#include <stdint.h>", "#include <string.h>",
             '#include "kernel_common.h"',
             "void harness(const double *x, const double *y, double *o) {"]
    lines += c_body(f, ["x[{k}]", "y[{k}]"], ["o[{k}]"], indent="  ")
    lines += ["}"]
    src = tmp_path / "harness.c"
    src.write_text("\n".join(lines) + "\n")
    from chainsym.artifacts.names import KERNEL_COMMON
    shutil.copyfile(KERNEL_COMMON, tmp_path / KERNEL_COMMON.name)
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    lib = tmp_path / "harness.so"
    res = subprocess.run([cc, "-O2", "-fPIC", "-shared", "-Wall", "-Werror",
                          "-Wno-unused-function", str(src), "-o", str(lib), "-lm"],
                         capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return C.CDLL(str(lib))


def test_every_emitted_operation_matches_casadi(tmp_path):
    x, y = ca.SX.sym("x", 3), ca.SX.sym("y", 2)
    a, b = x[0], y[0]                     # a in (-1, 1); b in (0.5, 2); x[2] in (1.1, 3)
    p, q = x[2], y[1]
    exprs = [a + b, a - b, a * b, a / b, -a, ca.exp(a), ca.log(b), b ** a, ca.constpow(b, 3),
             ca.sqrt(b), a * a, 2 * a, ca.sin(a), ca.cos(a), ca.tan(a), ca.asin(a),
             ca.acos(a), ca.atan(a), a < b, a <= b, a == b, a != b, ca.logic_not(a),
             ca.logic_and(a, b), ca.logic_or(a, b), ca.floor(3 * a), ca.ceil(3 * a),
             ca.fmod(b, 0.3), ca.fabs(a), ca.sign(a), ca.sign(a - a), ca.copysign(b, a),
             ca.if_else(a < 0, b, 0), ca.erf(a), ca.fmin(a, b), ca.fmax(a, b), 1 / b,
             ca.sinh(a), ca.cosh(a), ca.tanh(a), ca.asinh(a), ca.acosh(p), ca.atanh(a / 2),
             ca.atan2(a, b), ca.log1p(b), ca.expm1(a), ca.hypot(a, b), ca.SX(0.25), q * x[1],
             ca.SX(-1.5e-300) * a]
    f = ca.Function("ops", [x, y], [ca.vertcat(*exprs)])
    ops = {f.instruction_id(k) for k in range(f.n_instructions())}
    lib = _compile_harness(f, tmp_path)
    dp = C.POINTER(C.c_double)
    lib.harness.argtypes = [dp, dp, dp]
    for _ in range(64):
        xv = np.array([RNG.uniform(-0.99, 0.99), RNG.uniform(-2, 2), RNG.uniform(1.1, 3)])
        yv = np.array([RNG.uniform(0.5, 2), RNG.uniform(-2, 2)])
        out = np.zeros(len(exprs))
        lib.harness(xv.ctypes.data_as(dp), yv.ctypes.data_as(dp), out.ctypes.data_as(dp))
        want = np.asarray(f(xv, yv)).ravel()
        np.testing.assert_allclose(out, want, rtol=1e-14, atol=1e-300)
    assert len(ops) >= 40                 # the table is exercised, not a handful of ops


def test_an_operation_without_a_c_form_is_refused():
    x = ca.SX.sym("x")
    f = ca.Function("bad", [x], [ca.erfinv(x)])
    with pytest.raises(KernelError, match="no C form"):
        c_body(f, ["x[{k}]"], ["o[{k}]"])


def _team_spec(m: int, law: str, dt: float = 1e-3):
    d = yaml.safe_load(PAPER.read_text())
    d["team"] = {"count": m, "initial": {"seed": 3, "box": [[-1, 1], [-1, 1], [-0.5, 0.5]]}}
    d["graph"] = {"kind": "random", "degree": 3, "seed": 2, "directed": True,
                  "leader": {"r1": 1.0, "r7": 0.5}}
    d["controller"]["law"] = law
    d["simulation"].update({"dt": dt, "t_final": 0.05, "record_every": 10})
    return load_spec_text(yaml.safe_dump(d), source="<test>")


@pytest.mark.parametrize("law", ["kinematic", "adaptive"])
def test_two_threads_give_the_serial_numbers(build, law):
    spec = _team_spec(300, law)                      # above the driver's OpenMP threshold
    art = build(spec)
    if not art.manifest.compiler.openmp:
        pytest.skip("the compiler has no OpenMP")
    one = simulate(spec, artifact=art, threads=1)
    two = simulate(spec, artifact=art, threads=2)
    assert one.complete and two.complete
    assert (one.summary.threads, two.summary.threads) == (1, 2)
    for k in ("x", "z", "eta"):
        np.testing.assert_array_equal(one.data[k], two.data[k])


def test_non_finite_state_stops_every_thread_at_the_same_step(build):
    spec = _team_spec(300, "kinematic")
    spec = replace(spec, simulation=replace(spec.simulation, dt=0.3, t_final=60.0,
                                            record_every=20))
    art = build(spec)
    one = simulate(spec, artifact=art, threads=1)
    two = simulate(spec, artifact=art, threads=2)
    assert not one.complete and "non-finite" in one.reason
    assert one.reason == two.reason
    assert one.data["t"].size == two.data["t"].size


@pytest.mark.slow
def test_vectorised_build_agrees_with_the_strict_build(build, gen_root):
    from chainsym.artifacts.cache import generate
    spec = _team_spec(40, "kinematic")
    strict = simulate(spec, artifact=build(spec))
    fast_art = generate(spec, root=gen_root, fast_math=True)
    assert "-ffast-math" in fast_art.manifest.flags
    fast = simulate(spec, artifact=fast_art)
    assert "-ffast-math" in fast.summary.flags and "-ffast-math" not in strict.summary.flags
    ref = np.max(np.abs(strict.data["x"]))
    assert np.max(np.abs(fast.data["x"] - strict.data["x"])) <= 1e-9 * ref
    # what `chainsym doctor` says about vectorisation holds for the real artifact
    from chainsym.artifacts.compiler import find_compiler, vector_libm
    nm = shutil.which("nm")
    if nm is not None:
        syms = subprocess.run([nm, "-D", str(fast_art.library)], capture_output=True,
                              text=True).stdout
        assert ("_ZGV" in syms) == (vector_libm(find_compiler()) is not None)
