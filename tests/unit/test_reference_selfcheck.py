"""Self-checks of the independent reference implementation (tests/reference/).

These pin the reference to docs/math.md by independent routes (closed forms, ODE flows, complex
steps, finite differences, closed-loop identities), so that comparisons of chainsym against
it mean something. They do not touch chainsym.
"""
from __future__ import annotations

import math
import pathlib
import sys

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
from reference.expr import compile_expr  # noqa: E402
from reference.group import (  # noqa: E402
    Mz_matrix, dilation, g1_field, group_exp, group_exp_jvp, group_inverse, group_product,
    right_jacobian_inv, shift_exp_matrix)
from reference.laws import KinematicLaw, dynamic_rhs, kinematic_rhs  # noqa: E402
from reference.scenario import Scenario  # noqa: E402
from reference.simulate import simulate  # noqa: E402
from reference.transverse import G_matrix, transverse, transverse_factor, z_of, z_rate  # noqa: E402

SPECS = pathlib.Path(__file__).resolve().parents[2] / "specs"


def load(name):
    with open(SPECS / f"{name}.yaml") as fh:
        return yaml.safe_load(fh)


# --------------------------------------------------------------------------------------------
# group (docs/math.md, section 2)
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [3, 4, 5])
def test_group_axioms(n):
    rng = np.random.default_rng(n)
    x, y, w = rng.normal(size=(3, 50, n))
    zero = np.zeros((50, n))
    P, inv = group_product, group_inverse
    assert np.allclose(P(P(x, y), w), P(x, P(y, w)), atol=1e-12)
    assert np.allclose(P(x, zero), x, atol=0) and np.allclose(P(zero, x), x, atol=0)
    assert np.allclose(P(x, inv(x)), 0, atol=1e-12)
    assert np.allclose(P(inv(x), x), 0, atol=1e-12)
    # n = 3 product as printed
    if n == 3:
        expect = np.stack([x[:, 0] + y[:, 0], x[:, 1] + y[:, 1],
                           x[:, 2] + y[:, 2] + x[:, 1] * y[:, 0]], axis=-1)
        assert np.allclose(P(x, y), expect, atol=1e-14)
    # dilation is an automorphism
    s = 1.7
    assert np.allclose(dilation(s, P(x, y)), P(dilation(s, x), dilation(s, y)),
                       atol=1e-11)
    # dl_x(0) = [g1(x), e2, ..., en], by complex step of y -> x.y at y = 0
    h = 1e-30
    for k in range(n):
        dy = np.zeros(n)
        dy[k] = 1.0
        col = P(x.astype(complex), 1j * h * dy[None, :]).imag / h
        expect = g1_field(x) if k == 0 else np.broadcast_to(dy, x.shape)
        assert np.allclose(col, expect, atol=1e-13)
    # dr_y(x) = d(x.y)/dx = blockdiag(1, e^{y1 N}); right_jacobian_inv(f) = dr_{f^-1}, so
    # dr_y = right_jacobian_inv(y^{-1})
    D = right_jacobian_inv(inv(y))
    assert np.allclose(D[:, 1:, 1:], shift_exp_matrix(y[:, 0], n - 1), atol=1e-14)
    for k in range(n):
        dx = np.zeros(n)
        dx[k] = 1.0
        col = P(x + 1j * h * dx, y).imag / h
        assert np.allclose(col, D[:, :, k], atol=1e-12)


@pytest.mark.parametrize("n", [3, 4, 5])
def test_exp_is_flow_of_left_invariant_field(n):
    """exp(c1 X1 + sum cj Xj) = time-1 flow from 0 of x' = c1 g1(x) + sum_j cj e_j."""
    rng = np.random.default_rng(10 + n)
    c = rng.normal(size=n)
    const = c.copy()
    const[0] = 0.0
    sol = solve_ivp(lambda t, x: c[0] * g1_field(x) + const, (0, 1), np.zeros(n),
                    rtol=1e-12, atol=1e-13)
    assert np.allclose(group_exp(c), sol.y[:, -1], atol=1e-10)
    # the specialised factor used by transverse() is the same exp
    for k in range(n - 2):
        b, e = rng.normal(), 0.3 + rng.random()
        cc = np.zeros(n)
        cc[0], cc[k + 1] = e * math.sin(b), e * math.cos(b)
        F, dF = transverse_factor(np.array(b), np.array(e), k, n)
        assert np.allclose(F, group_exp(cc), atol=1e-14)
        dcc = np.zeros(n)
        dcc[0], dcc[k + 1] = e * math.cos(b), -e * math.sin(b)
        assert np.allclose(dF, group_exp_jvp(cc, dcc), atol=1e-14)


# --------------------------------------------------------------------------------------------
# transverse function (section 3)
# --------------------------------------------------------------------------------------------

def test_transverse_n4_closed_form():
    rng = np.random.default_rng(4)
    b = rng.uniform(-4, 4, size=(200, 2))
    e1, e2 = 0.15, 0.3
    f, _ = transverse(b, np.array([e1, e2]))
    s1, c1, s2, c2 = np.sin(b[:, 0]), np.cos(b[:, 0]), np.sin(b[:, 1]), np.cos(b[:, 1])
    expect = np.stack([
        e1 * s1 + e2 * s2,
        e1 * c1,
        e2 * c2 + e1 ** 2 / 4 * np.sin(2 * b[:, 0]),
        e2 ** 2 / 4 * np.sin(2 * b[:, 1]) + e1 * e2 * s1 * c2 + e1 ** 3 / 6 * s1 ** 2 * c1,
    ], axis=-1)
    assert np.allclose(f, expect, atol=1e-15)
    _, dfdb = transverse(b, np.array([e1, e2]))
    detG = np.linalg.det(G_matrix(f, dfdb))
    expect_det = (e1 ** 2 * e2 / 4) * (e2 + 4 / 3 * e1 * s1 * s2 + 1 / 3 * e1 ** 2 * s1 * c1 * c2)
    assert np.allclose(detG, expect_det, atol=1e-14)


def test_transverse_n3_eq40_and_det():
    b = np.linspace(-7, 7, 301)[:, None]
    eps = 0.2
    f, dfdb = transverse(b, np.array([eps]))
    bb = b[:, 0]
    assert np.allclose(f, np.stack([eps * np.sin(bb), eps * np.cos(bb),
                                    eps ** 2 / 4 * np.sin(2 * bb)], -1), atol=1e-15)
    assert np.allclose(dfdb[:, :, 0], np.stack([eps * np.cos(bb), -eps * np.sin(bb),
                                                eps ** 2 / 2 * np.cos(2 * bb)], -1), atol=1e-15)
    assert np.allclose(np.linalg.det(G_matrix(f, dfdb)), -eps ** 2 / 2, atol=1e-15)
    # and M_z for n = 3 as printed: [[1,0,0],[0,1,0],[z2,-f1,1]]
    z = np.random.default_rng(3).normal(size=(301, 3))
    M = Mz_matrix(z, f)
    expect = np.zeros((301, 3, 3))
    expect[:, 0, 0] = expect[:, 1, 1] = expect[:, 2, 2] = 1
    expect[:, 2, 0], expect[:, 2, 1] = z[:, 1], -f[:, 0]
    assert np.allclose(M, expect, atol=0)


@pytest.mark.parametrize("n", [3, 4, 5])
def test_dfdbeta_matches_complex_step(n):
    rng = np.random.default_rng(20 + n)
    beta = rng.uniform(-3, 3, size=(20, n - 2))
    eps = 0.1 * 2.0 ** np.arange(n - 2)
    _, dfdb = transverse(beta, eps)
    h = 1e-30
    for k in range(n - 2):
        bc = beta.astype(complex)
        bc[:, k] += 1j * h
        fc, _ = transverse(bc, eps)
        assert np.allclose(dfdb[:, :, k], fc.imag / h, atol=1e-14)


# --------------------------------------------------------------------------------------------
# z and its derivative (section 4)
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [3, 4, 5])
def test_z_rate_chain_rule_vs_central_difference_on_a_curve(n):
    """z(t) = x(t) . f(beta(t))^{-1} along an analytic curve; x', beta' exact."""
    rng = np.random.default_rng(30 + n)
    A, w = rng.normal(size=(2, n)), rng.uniform(0.5, 2.0, size=n)
    Bb, wb = rng.normal(size=(2, n - 2)), rng.uniform(0.5, 3.0, size=n - 2)
    eps = 0.2 * 2.0 ** np.arange(n - 2)
    x = lambda t: A * np.sin(w * t) + 0.3 * t
    xd = lambda t: A * w * np.cos(w * t) + 0.3
    b = lambda t: Bb * np.cos(wb * t) + t
    bd = lambda t: -Bb * wb * np.sin(wb * t) + 1.0

    def z(t):
        f, _ = transverse(b(t)[None], eps)
        return z_of(x(t)[None], f)[0]

    h = 1e-5
    for t in (0.0, 0.37, 1.9):
        f, dfdb = transverse(b(t)[None], eps)
        zt = z_of(x(t)[None], f)
        chain = z_rate(xd(t)[None], bd(t)[None], zt, f, dfdb)[0]
        fd = (z(t + h) - z(t - h)) / (2 * h)
        assert np.allclose(chain, fd, rtol=1e-7, atol=1e-8)


@pytest.mark.parametrize("name", ["paper-unicycle", "chained4"])
def test_z_rate_along_simulated_trajectory(name):
    """Along the RK4 closed loop: chain-rule z' vs central difference of the recorded z, and
    the closed-loop identity z' = -(e + Delta) + dr_{f^-1} phi of Theorem 1."""
    spec = load(name)
    sc = Scenario(spec)
    delta = [1.2, 2.3, 1.9, 1.0][:sc.n]
    dt, steps = 1e-5, 6
    out = simulate(spec, "kinematic", steps * dt, dt, delta=delta)
    law = KinematicLaw(sc, None, delta)
    for i in (2, 3):
        s = {"beta": out["beta"][i], "L": out["qd"][i] if sc.form == "A" else out["xd"][i]}
        if sc.form == "A":
            s["q"] = out["q"][i]
        else:
            s["x"] = out["x"][i]
        t = out["t"][i]
        _, dg = kinematic_rhs(sc, law, t, s, diagnostics=True)
        chain = z_rate(dg["x_dot"], dg["beta_dot"], dg["z"], dg["f"], dg["dfdb"])
        fd = (out["z"][i + 1] - out["z"][i - 1]) / (2 * dt)
        scale = np.abs(chain).max()
        assert np.abs(chain - fd).max() < 1e-6 * scale
        if sc.form == "A":
            phi = np.zeros_like(dg["x"])
            phi[:, 2] = -sc.slip(s["q"], t)
        else:
            phi = sc.phi(dg["x"], t)
        ident = -(dg["e"] + dg["Delta"]) + np.einsum("mij,mj->mi", dg["D"], phi)
        assert np.allclose(chain, ident, atol=1e-11 * scale)


# --------------------------------------------------------------------------------------------
# dynamics (sections 6-7)
# --------------------------------------------------------------------------------------------

def _dyn_state(sc, rng):
    return {"beta": rng.normal(size=(sc.m, 1)), "L": np.array([0.1, 0.2, 0.3]),
            "q": sc.q0 + 0.1 * rng.normal(size=sc.q0.shape), "u": rng.normal(size=(sc.m, 2)),
            "a_hat": np.array([[8.0, 4.0]] * sc.m)}


@pytest.mark.parametrize("kind", ["adaptive", "robust"])
def test_dynamic_closed_loop_identities(kind):
    """Property 2 (M~ eta' + C~ eta = Y a) and, from the true plant, the error equation
    M~ v~' + C~ v~ = -K v~ + Y (a_hat - a) - Lambda (adaptive; robust: Y a_bar - gamma_a ...);
    eta' by complex step agrees with a central difference."""
    spec = load("paper-unicycle")
    sc = Scenario(spec)
    delta = [1.2024, 2.33, 1.87]
    law = KinematicLaw(sc, None, delta)
    gains = {"K": np.array([20.0, 20.0]), "Gamma": np.array([0.1, 0.1]), "gamma_a": 3.0,
             "a_bar": np.array([[10.0, 5.0]] * sc.m)}
    s = _dyn_state(sc, np.random.default_rng(7))
    t = 0.7
    d, tau, dg = dynamic_rhs(sc, law, kind, t, s, gains)
    x, xdot, u, udot = dg["x"], dg["x_dot"], s["u"], d["u"]
    x3, x3d = x[:, 2], xdot[:, 2]
    m, I = sc.params["m"], sc.params["I"]
    Mt = np.zeros((sc.m, 2, 2))
    Mt[:, 0, 0], Mt[:, 0, 1], Mt[:, 1, 0], Mt[:, 1, 1] = I + m * x3 ** 2, m * x3, m * x3, m
    Ct = np.zeros((sc.m, 2, 2))
    Ct[:, 0, 0], Ct[:, 1, 0] = m * x3 * x3d, m * x3d
    a = np.stack([m, I], -1)
    mv = lambda A, v: np.einsum("mij,mj->mi", A, v)
    eta, etad, Y = dg["eta"], dg["eta_dot"], dg["Y"]
    scale = np.abs(mv(Mt, etad)).max()
    assert np.allclose(mv(Mt, etad) + mv(Ct, eta), mv(Y, a), atol=1e-12 * scale)
    vdot = np.stack([-udot[:, 1], udot[:, 0] + x3d * u[:, 1] + x3 * udot[:, 1]], -1)
    vt, vtd = dg["v"] - eta, vdot - etad
    lhs = mv(Mt, vtd) + mv(Ct, vt)
    if kind == "adaptive":
        rhs = -gains["K"] * vt + mv(Y, s["a_hat"] - a) - dg["Lambda"]
    else:
        sgn = np.sign(np.einsum("mki,mk->mi", Y, vt))
        rhs = (-gains["K"] * vt + mv(Y, gains["a_bar"] - a) - 3.0 * mv(Y, sgn) - dg["Lambda"])
    assert np.allclose(lhs, rhs, atol=1e-12 * scale)
    # eta' against a central difference of eta(x, beta, e, t) along (x', beta', e', 1)
    h = 1e-6
    arg = lambda sg: law(x + sg * h * xdot, s["beta"] + sg * h * d["beta"],
                         dg["e"] + sg * h * dg["e_dot"], t + sg * h, s["q"] + sg * h * d["q"])
    fd = (arg(1)["eta"] - arg(-1)["eta"]) / (2 * h)
    assert np.allclose(etad, fd, rtol=1e-6, atol=1e-6 * np.abs(etad).max())


def test_outputs_shapes_and_recording():
    spec = load("paper-unicycle")
    spec["simulation"]["initial_velocity"] = "rest"
    out = simulate(spec, "robust", 0.004, 1e-4, record_every=10)
    assert out["t"].shape == (5,) and np.allclose(out["t"], [0, 1e-3, 2e-3, 3e-3, 4e-3])
    for key, shape in [("x", (5, 5, 3)), ("xd", (5, 3)), ("z", (5, 5, 3)), ("beta", (5, 5, 1)),
                       ("q", (5, 5, 3)), ("qd", (5, 3)), ("u", (5, 5, 2)), ("tau", (5, 5, 2)),
                       ("a_hat", (5, 5, 2))]:
        assert out[key].shape == shape, key
    assert np.all(out["u"][0] == 0)                      # initial_velocity: rest
    out4 = simulate(load("chained4"), "kinematic", 0.002, 1e-3)
    assert out4["x"].shape == (3, 4, 4) and out4["beta"].shape == (3, 4, 2)
    assert np.allclose(out4["beta"][0, 3], [0.5, -0.5])  # beta0 override


def test_expression_compiler_is_restricted():
    f = compile_expr("1.2024*cos(0.5*t) + Abs(-x2)**2 - pi", ["t", "x2"])
    assert math.isclose(f({"t": 1.0, "x2": 3.0}), 1.2024 * math.cos(0.5) + 9 - math.pi)
    for bad in ["__import__('os')", "t.real", "x[0]", "lambda: 1", "foo(t)", "y + 1",
                "sin(t, key=1)", "'a'"]:
        with pytest.raises((ValueError, SyntaxError)):
            compile_expr(bad, ["t", "x"])


# --------------------------------------------------------------------------------------------
# Theorem 1 on the paper scenario
# --------------------------------------------------------------------------------------------

@pytest.mark.slow
def test_paper_unicycle_kinematic_tracking():
    """dt = 1e-3, t = 10 s, the spec's smoothing (decay 1, floor 1e-2).

    Observed with this reference: max_j ||z_j - x_d|| = 0.0855 and max_j ||x_j - x_d|| = 0.2505
    at t = 10 (from 1.489 / 1.673 at t = 0). The error is not monotone: with floor 1e-2 the
    ultimate bound of Theorem 1 is large, and the z error swings between ~0.1 and ~1 with the
    leader's period over [0, 20]; t = 10 is near a minimum. x - x_d stays O(eps) = O(0.2).
    """
    spec = load("paper-unicycle")
    out = simulate(spec, "kinematic", 10.0, 1e-3, record_every=1000)
    ez = np.linalg.norm(out["z"] - out["xd"][:, None, :], axis=-1).max(axis=1)
    ex = np.linalg.norm(out["x"] - out["xd"][:, None, :], axis=-1).max(axis=1)
    assert np.isfinite(out["x"]).all()
    assert ez[0] > 1.4
    assert ez[-1] < 0.1
    assert ex[-1] < 0.45        # eps = 0.3: x tracks x_d up to the transverse function


# --------------------------------------------------------------------------------------------
# network (docs/math.md, section 13)
# --------------------------------------------------------------------------------------------
from reference import network as rnet  # noqa: E402

_MASK = 2 ** 64 - 1
_G = 0x9E3779B97F4A7C15


def _mix_int(x: int) -> int:
    """mix of docs/math.md with Python integers (an independent route to the uint64 one)."""
    x ^= x >> 30
    x = (x * 0xBF58476D1CE4E5B9) & _MASK
    x ^= x >> 27
    x = (x * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


def _word_int(seed: int, k: int, s: int, p: int, i: int) -> int:
    key = _mix_int(_mix_int(_mix_int((seed + _G) & _MASK) ^ ((k + _G) & _MASK))
                   ^ ((4 * p + s + _G) & _MASK))
    return _mix_int((key + (i + 1) * _G) & _MASK)


def test_network_rng_is_the_text_bit_for_bit():
    # mix is SplitMix64's finaliser: its first output from state 0 is mix(gamma)
    assert int(rnet.mix(np.array([_G], dtype=np.uint64))[0]) == 0xE220A8397B1DCDAF
    for seed, k, s in ((0, 0, 0), (7, 12345, 3), (2 ** 63 - 1, 2 * 10 ** 9, 2)):
        p = np.array([0, 1, 5, 999_999])
        w = rnet.words(rnet.keys(seed, k, s, p), 9)
        for a, pp in enumerate(p):
            for i in range(9):
                assert int(w[a, i]) == _word_int(seed, k, s, int(pp), i)
    u = rnet.uniform(np.array([0, _MASK], dtype=np.uint64))
    assert u[0] == 0.0 and u[1] == 1.0 - 2.0 ** -53


def test_network_rng_statistics():
    """Uniform words: mean 1/2, variance 1/12, every bit fair, consecutive words uncorrelated;
    Box-Muller: mean 0, standard deviation 1; the loss fraction converges to loss."""
    links = np.arange(200_000)
    w = rnet.words(rnet.keys(11, 3, 1, links), 5)
    u = rnet.uniform(w)
    assert abs(u.mean() - 0.5) < 3e-3 and abs(u.var() - 1 / 12) < 2e-3
    assert abs(np.corrcoef(u[:, 1], u[:, 2])[0, 1]) < 1e-2
    bits = (w[:, 0, None] >> np.arange(64, dtype=np.uint64)) & np.uint64(1)
    assert np.abs(bits.mean(axis=0) - 0.5).max() < 5e-3
    z = rnet.normal(u[:, 1], u[:, 2])
    assert abs(z.mean()) < 1e-2 and abs(z.std() - 1) < 1e-2
    assert abs(np.mean(np.abs(z) < 1.96) - 0.95) < 3e-3
    for loss in (0.05, 0.3, 0.9):
        lost = np.mean(u[:, 0] < loss)
        assert abs(lost - loss) < 4 * math.sqrt(loss * (1 - loss) / links.size)
    # draws change with every coordinate of (seed, k, s, p)
    base = rnet.words(rnet.keys(11, 3, 1, links[:4]), 1)
    for other in (rnet.keys(12, 3, 1, links[:4]), rnet.keys(11, 4, 1, links[:4]),
                  rnet.keys(11, 3, 2, links[:4]), rnet.keys(11, 3, 1, links[1:5])):
        assert not np.any(rnet.words(other, 1) == base)


def _two_agents(**network):
    """c1 hears the leader, c2 hears c1 (a directed chain), with a network block."""
    spec = load("chained4")
    spec["team"]["agents"] = spec["team"]["agents"][:2]
    spec["graph"] = {"directed": True, "edges": [["c1", "c2"]], "leader": {"c1": 1.0}}
    spec["network"] = network
    return spec


def test_network_links_hold_and_first_delivery():
    """Links are (receiver, sender) sorted receiver-major, the leader's link to j is P + j;
    loss 1 loses every message but the first after t = 0 and after a switch; a lost message
    leaves the held value (own values are always current)."""
    spec = _two_agents(loss=1.0, schedule=[{"t": 0.01, "edges": [["c2", "c1"]],
                                             "directed": True, "leader": {"c2": 2.0}}])
    net = rnet.NetworkExchange(spec, ["c1", "c2"], np.zeros((2, 4)), 1e-3, 100)
    z0, z1, z2 = (np.full((2, 4), v) + np.array([[0.0], [1.0]]) for v in (1.0, 5.0, 9.0))
    xd0, xd1 = np.zeros(4), np.ones(4)
    net.at(0, 0)
    assert list(net.graph.ids) == [0, 1]            # link 0: c2 hears c1; link 1 = P + 0
    e = net.first(z0, xd0)
    np.testing.assert_array_equal(e, np.stack([z0[0] - xd0, z0[1] - z0[0]]))
    np.testing.assert_array_equal(net.first(z1, xd1), e)    # the same exchange: as heard
    net.at(0, 1)
    e = net.first(z1, xd1)                           # lost: held z0[0] and xd0
    np.testing.assert_array_equal(e, np.stack([z1[0] - xd0, z1[1] - z0[0]]))
    net.at(10, 0)                                    # the switch: c1 hears c2, b_2 = 2
    assert list(net.graph.ids) == [0, 2]
    e = net.first(z2, xd1)
    np.testing.assert_array_equal(e, np.stack([z2[0] - z2[1], 2 * (z2[1] - xd1)]))
    net.at(10, 1)
    e = net.first(z1, xd0)
    np.testing.assert_array_equal(e, np.stack([z1[0] - z2[1], 2 * (z1[1] - xd1)]))
    assert (net.messages, net.lost_count) == (8, 4)


def test_network_delay_stage_rule():
    """Stage s of step k hears the senders' (and the leader's) stage-s values of step
    k - D; before step D those of stage 0 of step 0."""
    spec = _two_agents(delay=0.002)                  # D = 2 steps of 1 ms
    net = rnet.NetworkExchange(spec, ["c1", "c2"], np.zeros((2, 4)), 1e-3, 100)
    value = lambda k, s: np.full((2, 4), 10.0 * k + s)   # noqa: E731
    for k in range(5):
        for s in range(4):
            net.at(k, s)
            e = net.first(value(k, s), value(k, s)[0] + 0.5)
            src = (k - 2, s) if k >= 2 else (0, 0)
            heard = 10.0 * src[0] + src[1]
            np.testing.assert_array_equal(e[1], value(k, s)[1] - heard)
            np.testing.assert_array_equal(e[0], value(k, s)[0] - (heard + 0.5))


def test_network_noise_on_received_values():
    spec = _two_agents(noise=0.01, seed=3)
    net = rnet.NetworkExchange(spec, ["c1", "c2"], np.zeros((2, 4)), 1e-3, 100)
    net.at(7, 2)
    z = np.arange(8.0).reshape(2, 4)
    e = net.first(z, np.zeros(4))
    w = rnet.words(rnet.keys(3, 7, 2, np.array([0, 1])), 17)
    u = rnet.uniform(w)
    c = np.arange(4)
    noise = 0.01 * rnet.normal(u[:, 2 * c + 1], u[:, 2 * c + 2])
    np.testing.assert_allclose(e[1], z[1] - (z[0] + noise[0]), rtol=0, atol=1e-15)
    np.testing.assert_allclose(e[0], z[0] - noise[1], rtol=0, atol=1e-15)


def test_network_switch_steps_and_the_ideal_limit():
    assert rnet.first_step(0.5, 1e-3) == 500 and rnet.first_step(0.5004, 1e-3) == 501
    assert rnet.first_step(0.5 - 1e-13, 1e-3) == 500
    spec = load("chained4")
    ideal = simulate(spec, "kinematic", 0.2, 1e-3, record_every=10)
    spec["network"] = {"loss": 0.0, "noise": 0.0}
    zero = simulate(spec, "kinematic", 0.2, 1e-3, record_every=10)
    np.testing.assert_allclose(zero["x"], ideal["x"], rtol=0, atol=1e-13)
    assert int(zero["messages"]) == 200 * 4 * (4 + 2) and int(zero["messages_lost"]) == 0
    spec["network"] = {"loss": 0.3, "seed": 1}
    lossy = simulate(spec, "kinematic", 0.5, 1e-3, record_every=50)
    frac = int(lossy["messages_lost"]) / int(lossy["messages"])
    assert abs(frac - 0.3) < 4 * math.sqrt(0.21 / int(lossy["messages"]))
    assert np.abs(lossy["x"][-1] - ideal["x"][-1]).max() > 1e-6
    # a schedule alone: the ideal exchange over the graph in force
    spec["network"] = {"schedule": [{"t": 0.1, "kind": "ring", "directed": True,
                                     "leader": {"c1": 1.0, "c3": 1.0}}]}
    same = simulate(spec, "kinematic", 0.2, 1e-3, record_every=10)   # chained4's own graph
    np.testing.assert_allclose(same["x"], ideal["x"], rtol=0, atol=1e-13)
    assert "messages" in same
