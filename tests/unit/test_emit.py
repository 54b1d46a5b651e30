"""Emitted CasADi functions against an independent SymPy route.

Every function is loaded back from a generated artifact (compiled: casadi.external on the
.so; vm: deserialised), for both backends and for n = 3 (paper-unicycle, form A) and n = 4
(chained4, form B), and compared at >= 100 random points with the SymPy expressions of the
Derivation, lambdified and assembled in NumPy (the law core is solved with
numpy.linalg.solve on chi, where the emitted code uses the closed-form M_z^{-1} and G^{-1}
or a CasADi solve). Agreement: max|a - b| <= 1e-12 * max(1, max|b|).
"""

from __future__ import annotations

import math
import os
import pickle
import shutil
import subprocess

import numpy as np
import pytest
import sympy as sp

from chainsym.fileio import locked as _locked
from chainsym.model.symbols import T_SYM, sym
from conftest import SPEC_FILES, Memo, run_dir


NPTS = 128
RTOL = 1e-12
BACKENDS = ("compiled", "vm")
SPECS = tuple(SPEC_FILES)


@pytest.fixture(scope="session")
def derivation(specs, tmp_path_factory):
    from chainsym.derivation.derive import derive
    folder = run_dir(tmp_path_factory) / "chainsym-derivations"
    folder.mkdir(parents=True, exist_ok=True)

    def make(name):
        target = folder / f"{name}.pickle"
        with _locked(folder / f".{name}.lock"):
            if target.exists():
                return pickle.loads(target.read_bytes())
            d = derive(specs(name), transversality=False)
            part = folder / f".{name}.part"
            part.write_bytes(pickle.dumps(d))
            os.replace(part, target)
            return d
    return Memo(make, warm=[(s,) for s in SPECS])


@pytest.fixture(scope="session")
def functions(artifact):
    from chainsym.runtime.engine import load_functions
    return Memo(lambda name, backend: load_functions(artifact(name, backend)))


@pytest.fixture(scope="session")
def ref(derivation):
    return Memo(lambda name: SympyRoute(derivation(name)))


# ---- the independent route ------------------------------------------------------------
def _lam(args, expr):
    f = sp.lambdify(list(args), expr, modules="numpy")
    shape = expr.shape if isinstance(expr, sp.MatrixBase) else None

    def call(*vals):
        out = np.asarray(f(*vals), dtype=float)
        return out.reshape(shape) if shape is not None else float(out)
    return call


class SympyRoute:
    """Lambdified Derivation expressions and a NumPy law core."""

    def __init__(self, d):
        self.d, self.n, self.spec = d, d.n, d.spec
        tr = d.transverse
        self.tr = tr
        xb = list(d.x) + list(tr.beta) + list(tr.eps)
        self.f = _lam(xb, tr.f)
        self.z = _lam(xb, d.z)
        self.G = _lam(xb, tr.G)
        self.chi = _lam(xb, d.chi)
        self.f1 = _lam(list(tr.beta) + list(tr.eps), sp.Matrix([tr.f[0]]))
        self.params = [sym(p) for p in self.spec.model.parameter_names]
        ct = d.chained
        if ct is not None:
            q, u, dd = list(ct.q), list(ct.u), list(ct.d)
            self.h = _lam(q + u + dd + self.params + [T_SYM], ct.h)
            self.state_map = _lam(q, ct.state_map)
            self.J = _lam(q, ct.J)
            self.T = _lam(q + self.params, ct.T)
            self.dist = [_lam(q + self.params + [T_SYM], sp.Matrix([dist.expr]))
                         for dist in self.spec.model.disturbances]
            self.gamma_raw = _lam(q + self.params + [T_SYM], d.gamma_raw)
            dyn = d.dynamics
            margs = q + u + list(dyn.dq) + list(dyn.xi) + list(dyn.dxi) + self.params
            self.mats = {k: _lam(margs, getattr(dyn, k))
                         for k in ("M_tilde", "C_tilde", "G_tilde", "B_tilde", "Y")}
        else:
            self.phi = _lam(list(d.x) + [T_SYM], d.phi)
            self.gamma_raw = _lam(list(d.x) + [T_SYM], d.gamma_raw)
        vel = sp.Matrix(list(self.spec.leader.velocities))
        self.leader_vel = _lam([T_SYM], vel)

    def law_core(self, x, beta, e, t, gamma, eps, delta, decay, floor):
        chi = self.chi(*x, *beta, *eps)
        Delta = (gamma + delta) * e / np.sqrt(e * e + math.exp(-decay * t) + floor)
        sol = np.linalg.solve(chi, -(e + Delta))
        eta, beta_dot = sol[:2], -sol[2:]
        z = self.z(*x, *beta, *eps).ravel()
        Lam = chi[:, :2].T @ e
        return eta, beta_dot, z, chi, Lam

    def gamma(self, raw, beta, eps):
        """|blockdiag(1, e^{-f1 N})| @ gamma_raw."""
        n = self.n
        f1 = float(self.f1(*beta, *eps)[0, 0])
        E = np.zeros((n, n))
        E[0, 0] = 1.0
        for i in range(n - 1):
            for j in range(i + 1):
                E[i + 1, j + 1] = (-f1) ** (i - j) / math.factorial(i - j)
        return np.abs(E) @ raw


# ---- helpers ------------------------------------------------------------------------------
def _np(v) -> np.ndarray:
    return np.asarray(v.full() if hasattr(v, "full") else v, dtype=float)


def _close(a, b, rtol=RTOL, what=""):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, (what, a.shape, b.shape)
    err = float(np.max(np.abs(a - b))) if a.size else 0.0
    scale = max(1.0, float(np.max(np.abs(b)))) if b.size else 1.0
    assert err <= rtol * scale, f"{what}: max|a-b| = {err:.3e}, scale {scale:.3g}"


def _eps(rng, n):
    base = np.array([0.3]) if n == 3 else np.array([0.15, 0.3])
    return base * rng.uniform(0.8, 1.2)


def _law_point(rng, n):
    return dict(x=rng.uniform(-1, 1, n), beta=rng.uniform(-np.pi, np.pi, n - 2),
                e=rng.uniform(-1, 1, n), t=rng.uniform(0, 5), gamma=rng.uniform(0, 1, n),
                eps=_eps(rng, n), delta=rng.uniform(0, 1, n), decay=rng.uniform(0.5, 2),
                floor=rng.uniform(0, 0.1))


LAW_ORDER = ("x", "beta", "e", "t", "gamma", "eps", "delta", "decay", "floor")

both = pytest.mark.parametrize("backend", BACKENDS)
each_spec = pytest.mark.parametrize("name", SPECS)


# ---- tests --------------------------------------------------------------------------------
@both
@each_spec
def test_transverse(functions, ref, name, backend):
    fn, r = functions(name, backend)["transverse"], ref(name)
    n = r.n
    rng = np.random.default_rng(1)
    for _ in range(NPTS):
        x, beta, eps = rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n - 2), _eps(rng, n)
        f, z, G = (_np(o) for o in fn(x, beta, eps))
        _close(f.ravel(), r.f(*x, *beta, *eps).ravel(), what="f")
        _close(z.ravel(), r.z(*x, *beta, *eps).ravel(), what="z")
        _close(G.reshape(n, n, order="F"), r.G(*x, *beta, *eps), what="G")


@both
@each_spec
def test_law_core(functions, ref, name, backend):
    fn, r = functions(name, backend)["law_core"], ref(name)
    n = r.n
    rng = np.random.default_rng(2)
    for _ in range(NPTS):
        p = _law_point(rng, n)
        eta, bd, z, chi, lam = (_np(o).ravel() for o in fn(*[p[k] for k in LAW_ORDER]))
        eta_r, bd_r, z_r, chi_r, lam_r = r.law_core(*[p[k] for k in LAW_ORDER])
        _close(eta, eta_r, what="eta")
        _close(bd, bd_r, what="beta_dot")
        _close(z, z_r, what="z")
        _close(chi.reshape(n, n, order="F"), chi_r, what="chi")
        _close(lam, lam_r, what="Lambda")


@both
@each_spec
def test_eta_dot_is_the_derivative_of_eta(functions, ref, name, backend):
    fns = functions(name, backend)
    core, etad = fns["law_core"], fns["eta_dot"]
    n = ref(name).n
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(NPTS):
        p = _law_point(rng, n)
        dx, dbeta, de = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n - 2), rng.uniform(-1, 1, n)

        def eta(s):
            q = dict(p, x=p["x"] + s * dx, beta=p["beta"] + s * dbeta, e=p["e"] + s * de,
                     t=p["t"] + s)
            return _np(core(*[q[k] for k in LAW_ORDER])[0]).ravel()
        fd = (eta(h) - eta(-h)) / (2 * h)
        got = _np(etad(p["x"], p["beta"], p["e"], p["t"], dx, dbeta, de, p["gamma"],
                       p["eps"], p["delta"], p["decay"], p["floor"])).ravel()
        _close(got, fd, rtol=1e-6, what="eta_dot vs central difference")


def _params(rng, spec):
    return np.array([v * rng.uniform(0.8, 1.2) for _, v in spec.model.parameters])


def _state_a(rng, nq):
    return np.concatenate([rng.uniform(-1, 1, nq - 1), rng.uniform(-np.pi, np.pi, 1)])


@both
def test_matrices(functions, ref, specs, backend):
    name = "paper-unicycle"
    fn, r, spec = functions(name, backend)["matrices"], ref(name), specs(name)
    rng = np.random.default_rng(4)
    nq = len(r.d.chained.q)
    for _ in range(NPTS):
        q, u, dq = _state_a(rng, nq), rng.uniform(-1, 1, 2), rng.uniform(-1, 1, nq)
        xi, dxi, c = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2), _params(rng, spec)
        outs = [_np(o) for o in fn(q, u, dq, xi, dxi, c)]
        args = [*q, *u, *dq, *xi, *dxi, *c]
        for k, got in zip(("M_tilde", "C_tilde", "G_tilde", "B_tilde", "Y"), outs):
            want = r.mats[k](*args)
            _close(got.reshape(want.shape, order="F"), want, what=k)


@both
def test_B_tilde_in_chained_coordinates(functions, ref, specs, backend):
    """B~ = (1/R)[[x3 - L, x3 + L], [1, 1]], not the report's [[x3 + L, x3 - L], [1, 1]]."""
    name = "paper-unicycle"
    fn, r, spec = functions(name, backend)["matrices"], ref(name), specs(name)
    names = list(spec.model.parameter_names)
    iR, iL = names.index("R"), names.index("L")
    rng = np.random.default_rng(5)
    for _ in range(NPTS):
        q = _state_a(rng, 3)
        c = _params(rng, spec)
        Bt = _np(fn(q, rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 3), np.zeros(2), np.zeros(2),
                    c)[3]).reshape(2, 2, order="F")
        x3 = float(r.state_map(*q)[2, 0])
        R, L = c[iR], c[iL]
        _close(Bt, np.array([[x3 - L, x3 + L], [1.0, 1.0]]) / R, what="B~")
        report = np.array([[x3 + L, x3 - L], [1.0, 1.0]]) / R
        assert np.max(np.abs(Bt - report)) > 1.0      # the entries differ by 2 L / R ~ 10


@both
@each_spec
def test_leader(functions, ref, artifact, name, backend):
    fn, r = functions(name, backend)["leader"], ref(name)
    n = r.n
    ng = artifact(name, backend).manifest.layout("kinematic").ng
    rng = np.random.default_rng(6)
    for _ in range(NPTS):
        t, g = rng.uniform(0, 20), rng.uniform(0, 1, ng)
        vel = r.leader_vel(t).ravel()
        if r.d.chained is not None:
            ct = r.d.chained
            qd = _state_a(rng, len(ct.q))
            defaults = [v for _, v in r.spec.model.parameters]
            sd_dot = r.h(*qd, *vel, *np.zeros(len(ct.d)), *defaults, t).ravel()
            xd = r.state_map(*qd).ravel()
            xd_dot = r.J(*qd) @ sd_dot
            sd = qd
        else:
            sd = rng.uniform(-1, 1, n)
            xd = sd
            xd_dot = np.array([vel[0], vel[1], *[vel[0] * sd[i - 1] for i in range(2, n)]])
            sd_dot = xd_dot
        got = [_np(o).ravel() for o in fn(sd, t, g)]
        _close(got[0], sd_dot, what="sd_dot")
        _close(got[1], xd, what="xd")
        _close(got[2], xd_dot, what="xd_dot")


@both
@each_spec
def test_kinematic_stage_functions(functions, ref, artifact, name, backend):
    """pre_kin, gam_kin, mid_kin and out_kin at random agent states, against the SymPy
    route: gamma = |blockdiag(1, e^{-f1 N})| gamma_raw, the law core in NumPy, and the plant
    h(q, T(q) eta, d(t)) (form A) or g1(x) eta1 + g2 eta2 + phi(x, t) (form B)."""
    fns, r = functions(name, backend), ref(name)
    Lo = artifact(name, backend).manifest.layout("kinematic")
    L = Lo.as_dict()
    n, nq, npar = r.n, L["nq"], L["n_params"]
    rng = np.random.default_rng(7)
    if r.d.chained is not None:
        # the paper robot: gamma_raw = (0, 0, 0.2), the bound of the slip P = 0.2 sin t
        raw = r.gamma_raw(0.1, 0.2, 0.3, *[v for _, v in r.spec.model.parameters], 1.0)
        np.testing.assert_allclose(raw.ravel(), [0.0, 0.0, 0.2], rtol=0, atol=1e-15)
    for _ in range(NPTS):
        q = _state_a(rng, nq) if r.d.chained is not None else rng.uniform(-1, 1, n)
        beta = rng.uniform(-np.pi, np.pi, n - 2)
        s = np.concatenate([q, beta])
        assert s.size == L["ns"] and Lo.slot("state", "beta").start == nq
        eps = _eps(rng, n)
        c = rng.uniform(0.1, 2.0, L["nc"])                 # K, Gamma, a_bar, gamma_a unused
        c[:npar] = _params(rng, r.spec)
        c[Lo.slot("consts", "eps")] = eps
        decay, floor = rng.uniform(0.5, 2), rng.uniform(0, 0.1)
        delta = rng.uniform(0, 1, n)
        g = np.concatenate([[decay, floor], delta])
        assert g.size == L["ng"]
        e, ed, t = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), rng.uniform(0, 5)
        par = c[:npar]
        if r.d.chained is not None:
            x = r.state_map(*q).ravel()
            raw = r.gamma_raw(*q, *par, t).ravel()
        else:
            x = q
            raw = r.gamma_raw(*x, t).ravel()
        gamma = r.gamma(raw, beta, eps)
        eta, bd, z, _, _ = r.law_core(x, beta, e, t, gamma, eps, delta, decay, floor)
        if r.d.chained is not None:
            u = r.T(*q, *par) @ eta
            dist = [float(dd(*q, *par, t)[0, 0]) for dd in r.dist]
            qdot = r.h(*q, *u, *dist, *par, t).ravel()
            sdot = np.concatenate([qdot, bd])
            out = np.concatenate([x, z, eta, u, np.zeros(2), eta])
        else:
            xdot = np.array([eta[0], eta[1], *[eta[0] * x[i - 1] for i in range(2, n)]])
            sdot = np.concatenate([xdot + r.phi(*x, t).ravel(), bd])
            out = np.concatenate([x, z, eta])
        args = (s, e, ed, t, c, g)
        _close(_np(fns["pre_kin"](*args)).ravel(), z, what="pre_kin")
        _close(_np(fns["gam_kin"](*args)).ravel(), gamma, what="gam_kin")
        _close(_np(fns["mid_kin"](*args)).ravel(), sdot, what="mid_kin")
        _close(_np(fns["out_kin"](*args)).ravel(), out, what="out_kin")


@each_spec
def test_generated_c_compiles_cleanly(artifact, name, tmp_path):
    """The artifact's C compiles with -Wall -Wextra -Werror. -Wno-unused-parameter is the
    one warning switched off: CasADi's generated functions all take (arg, res, iw, w, mem)
    and most leave iw, w and mem unused (as do its *_release(int mem) stubs)."""
    from chainsym.artifacts.compiler import compiler_command
    cc = shutil.which(compiler_command())
    if cc is None:
        pytest.skip("no C compiler")
    art = artifact(name, "compiled")
    kernels = [k.source for k in art.manifest.kernels.values()]
    for f in ("chainsym_gen.c", "chainsym_gen.h", "driver.c", "kernel_common.h", *kernels):
        shutil.copyfile(art.path / f, tmp_path / f)
    for omp in (["-fopenmp"], ["-Wno-unknown-pragmas"]):     # with and without OpenMP
        cmd = [cc, "-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror",
               "-Wno-unused-parameter", *omp, "chainsym_gen.c", *kernels, "-o",
               "libcheck.so", "-lm"]
        res = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert res.returncode == 0, res.stderr[-4000:]
        assert "warning" not in res.stderr, res.stderr[-4000:]
    assert (tmp_path / "libcheck.so").stat().st_size > 0


def test_tangents_and_inverse_trig_powers_share_sin_and_cos():
    """tan x is translated as sin x / cos x and a product with cos(x)^-k or tan factors
    as one quotient (the car-like robot's chained map tan(phi) / (l cos(theta)^3)): no tan
    call, one division per product, the value of the expression; a product without such
    factors is translated as before (x / a / b: a division per factor)."""
    import casadi as ca
    from chainsym.codegen.translate import to_casadi
    th, ph, l, a, b = sp.symbols("theta phi l a b")
    xs = ca.SX.sym("x", 5)
    env = dict(zip((th, ph, l, a, b), [xs[i] for i in range(5)]))

    def ops(expr):
        f = ca.Function("f", [xs], [to_casadi(expr, env)])
        return [f.instruction_id(k) for k in range(f.n_instructions())], f

    point = [0.3, -0.4, 0.3, 1.7, -2.2]
    for expr in (sp.tan(ph) / (l * sp.cos(th) ** 3), sp.tan(th), sp.tan(ph) ** 2 * a,
                 a / (sp.cos(th) ** 4 * sp.cos(ph) ** 2), 3 * sp.sin(th) * sp.tan(ph) ** 2 * a
                 / (l ** 2 * sp.cos(th) ** 4)):
        got, f = ops(expr)
        assert ca.OP_TAN not in got, expr
        n_div = got.count(ca.OP_DIV) + got.count(ca.OP_INV)
        assert n_div <= 1 + sum(1 for x in sp.Mul.make_args(expr)
                                if x.is_Pow and not x.base.is_Function), expr
        want = float(expr.subs(dict(zip((th, ph, l, a, b), point))))
        assert abs(float(f(point)) - want) <= 1e-14 * abs(want), expr
    # untouched: no trigonometric ratio in the product
    got, _ = ops(a / l / b)
    assert got.count(ca.OP_DIV) == 2
    got, _ = ops(a * sp.sin(th) / l)
    assert ca.OP_SIN in got and got.count(ca.OP_DIV) == 1
