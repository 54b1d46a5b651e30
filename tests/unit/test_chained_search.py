"""The chained transform found from the kinematics alone (model.chained left out).

Every found transform is checked here by a route independent of the search: x(q) and
v = S(q) u are lambdified from the derivation's result and x is differentiated by central
differences along q' = g1 u1 + g2 u2 taken from the spec's kinematics (disturbances at 0),
at random points of the domain: x1' = v1, x2' = v2 and xi' = v1 x(i-1) must hold.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from chainsym.derivation.chained import derive_chained
from chainsym.derivation.chained_search import find_chained
from chainsym.errors import SpecError
from chainsym.model.symbols import sym
from chainsym.pipeline import load_spec

ROOT = Path(__file__).resolve().parents[2]
SPECS = ROOT / "specs"

TEMPLATE = """format: chainsym/1
name: {name}
model:
  parameters: {parameters}
  inertia_parameters: [m]
  configuration: {configuration}
  velocities: {velocities}
  inputs: [tau1, tau2]
  kinematics: {kinematics}
  dynamics:
    mass_matrix: [["m", 0], [0, "m"]]
    input_matrix: [[1, 0], [0, 1]]
{domain}team:
  agents:
    - {{name: a, q0: {q0}}}
graph:
  edges: []
  leader: {{a: 1.0}}
leader:
  q0: {q0}
  velocities: {leader}
controller:
  law: kinematic
  eps: {eps}
  K: [1.0, 1.0]
  Gamma: [0.1]
  a_bar: [1.0]
  gamma_a: 1.0
simulation: {{t_final: 1.0, dt: 1.0e-3, record_every: 10}}
"""


def _spec(name, configuration, velocities, kinematics, parameters="{m: 1.0}", domain=None):
    n = len(configuration)
    eps = "0.3" if n == 3 else str([round(0.2 * 2 ** k, 3) for k in range(n - 2)])
    dom = "" if domain is None else f"  domain: {domain}\n"
    text = TEMPLATE.format(name=name, parameters=parameters, configuration=configuration,
                           velocities=velocities, kinematics=kinematics, domain=dom,
                           q0=[0.0] * n, leader={v: "0.1" for v in velocities}, eps=eps)
    text = text.replace("'", "")
    return load_spec(text)


def _car_swapped():
    """The car-like robot with the steering rate as the first velocity: the generator is
    the second input."""
    return _spec("car-swapped", ["X", "Y", "theta", "phi"], ["w", "v"],
                 '{X: "v*cos(theta)", Y: "v*sin(theta)", theta: "v*tan(phi)/l", phi: "w"}',
                 "{m: 1.0, l: 0.3}", "{theta: [-1.2, 1.2], phi: [-1.0, 1.0]}")


def _wheels():
    """A differential drive with wheel speeds as velocities: the generator is u1 - u2."""
    return _spec("wheels", ["X", "Y", "theta"], ["wl", "wr"],
                 '{X: "R*(wl + wr)*cos(theta)/2", Y: "R*(wl + wr)*sin(theta)/2", '
                 'theta: "R*(wr - wl)/(2*L)"}', "{m: 1.0, R: 0.05, L: 0.2}")


def _independent_check(model, ct, samples: int = 40, seed: int = 3) -> float:
    """max relative residual of x1' = v1, x2' = v2, xi' = v1 x(i-1) at random points."""
    q = [sym(s) for s in model.configuration]
    u = [sym(s) for s in model.velocities]
    params = {sym(p): v for p, v in model.parameters}
    d0 = {sym(d.name): 0 for d in model.disturbances}
    x_of_q = sp.lambdify(q, [e.subs(params) for e in ct.state_map], "numpy")
    S = sp.Matrix(ct.S).subs(params)
    v_of = sp.lambdify(q + u, list(S * sp.Matrix(u)), "numpy")
    qdot = sp.lambdify(q + u, [sp.sympify(e).subs(d0).subs(params) for e in model.kinematics],
                       "numpy")
    rng = np.random.default_rng(seed)
    box = {name: (lo, hi) for name, lo, hi in model.domain}
    worst = 0.0
    h = 1e-6
    for _ in range(samples):
        qv = np.array([rng.uniform(*[0.9 * b for b in box.get(s, (-1.0, 1.0))])
                       for s in model.configuration])
        uv = rng.uniform(-1, 1, 2)
        dq = np.array(qdot(*qv, *uv), dtype=float)
        xp = np.array(x_of_q(*(qv + h * dq)), dtype=float)
        xm = np.array(x_of_q(*(qv - h * dq)), dtype=float)
        xdot = (xp - xm) / (2 * h)
        x = np.array(x_of_q(*qv), dtype=float)
        v1, v2 = np.array(v_of(*qv, *uv), dtype=float)
        want = np.concatenate([[v1, v2], v1 * x[1:-1]])
        worst = max(worst, float(np.max(np.abs(xdot - want) / (1 + np.abs(want)))))
    return worst


def _found(spec):
    model = spec.model
    assert not model.chained_given
    ct = derive_chained(model)
    assert ct.origin == "found" and ct.found is not None
    return model, ct


@pytest.mark.parametrize("name", ["car-like-auto", "paper-unicycle-auto"])
def test_bundled_auto_specs_satisfy_chained_form(name):
    model, ct = _found(load_spec(SPECS / f"{name}.yaml"))
    assert _independent_check(model, ct) < 1e-6


def test_generator_is_the_heading_rate_for_the_paper_robot():
    _, ct = _found(load_spec(SPECS / "paper-unicycle-auto.yaml"))
    assert ct.found.generator == "u2"
    assert ct.found.growth == (2, 3)


def test_generator_is_the_other_input():
    spec = _car_swapped()
    model, ct = _found(spec)
    assert ct.found.generator == "u2"
    assert _independent_check(model, ct) < 1e-6


def test_generator_is_a_recombination_of_the_inputs():
    model, ct = _found(_wheels())
    assert ct.found.generator in ("u1 - u2", "u1 + u2")
    assert _independent_check(model, ct) < 1e-6


@pytest.mark.slow
def test_tractor_trailer_transform():
    spec = load_spec(SPECS / "tractor-trailer.yaml")
    model, ct = _found(spec)
    assert ct.found.growth == (2, 3, 4, 5)
    assert str(ct.found.h1) == "X - d1*cos(theta1)"
    assert _independent_check(model, ct) < 1e-6


def test_input_is_derived_when_left_out():
    spec = load_spec(SPECS / "paper-unicycle.yaml")
    model = replace(spec.model, chained_input=())
    ct = derive_chained(model)
    given = derive_chained(spec.model)
    assert ct.origin == "given state, derived input"
    assert sp.simplify(sp.Matrix(ct.S) - sp.Matrix(given.S)) == sp.zeros(2, 2)


def test_given_input_that_differs_names_the_difference():
    spec = load_spec(SPECS / "paper-unicycle.yaml")
    bad = replace(spec.model, chained_input=(-sym("u2"), sym("u1") + 2 * sym("x3") * sym("u2")))
    with pytest.raises(SpecError) as err:
        derive_chained(bad)
    text = str(err.value)
    assert text.startswith("model.chained.input[1]:") and "difference" in text
    assert "v2 is not x2' along the kinematics" in text


def test_uncontrollable_system_is_refused_with_its_rank():
    spec = _spec("stuck", ["X", "Y", "theta"], ["u1", "u2"],
                 '{X: "u1", Y: "u2", theta: "0"}')
    with pytest.raises(SpecError) as err:
        find_chained(spec.model)
    text = str(err.value)
    assert "not controllable" in text and "span 2 of n = 3" in text and "(2, 2)" in text


def test_d1_not_involutive_is_refused_naming_the_bracket():
    """The (2, 3, 5) distribution of Cartan: controllable, but of no chained form."""
    spec = _spec("cartan", ["a1", "a2", "a3", "a4", "a5"], ["u1", "u2"],
                 '{a1: "u1", a2: "u2", a3: "a2*u1", a4: "a3*u1", a5: "a3*u2"}')
    with pytest.raises(SpecError) as err:
        find_chained(spec.model)
    text = str(err.value)
    assert "D1 = span{" in text and "is not involutive" in text and "leaves it" in text
    assert "(2, 3, 5)" in text


def test_search_never_runs_past_its_budget():
    spec = _car_swapped()
    t0 = time.perf_counter()
    with pytest.raises(SpecError) as err:
        find_chained(spec.model, budget=0.0)
    assert time.perf_counter() - t0 < 2.0
    assert "budget" in str(err.value) and "model.chained.state" in str(err.value)


@pytest.mark.slow
def test_search_budget_bounds_a_long_search():
    spec = load_spec(SPECS / "tractor-trailer.yaml")
    for budget in (0.5, 1.5):
        t0 = time.perf_counter()
        try:
            find_chained(spec.model, budget=budget)
        except SpecError as exc:
            assert "budget" in str(exc)
        # one step (a Lie derivative, a lambdified field) may finish after the deadline
        assert time.perf_counter() - t0 < budget + 3.0


def test_no_domain_proposes_one():
    """The car-like robot without model.domain: X-based transform singular at theta =
    +-pi/2; the check warns with a proposed domain."""
    spec = load_spec(SPECS / "car-like-auto.yaml")
    model = replace(spec.model, domain=())
    found = find_chained(model)
    assert found.proposed_domain
    names = {k for k, _, _ in found.proposed_domain}
    assert "theta" in names
    lo, hi = [(a, b) for k, a, b in found.proposed_domain if k == "theta"][0]
    assert -1.6 < lo < -1.0 and 1.0 < hi < 1.6


@pytest.mark.slow
@pytest.mark.parametrize("name", ["car-like-auto", "paper-unicycle-auto"])
def test_kinematic_law_converges_on_auto_specs(name, gen_root, monkeypatch):
    import chainsym
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    res = chainsym.simulate(load_spec(SPECS / f"{name}.yaml"), law="kinematic")
    s = res.summary.to_dict()
    assert s["complete"]
    z = res.data["z"]
    start = float(np.max(np.abs(z[0] - res.data["xd"][0])))
    assert s["max_final_z_error"] < 0.1 < start


def test_spec_without_dynamics_runs_the_kinematic_law_only():
    from chainsym.model.vocabulary import require_law
    spec = load_spec(SPECS / "tractor-trailer.yaml")
    assert not spec.model.dynamics_given and spec.n == 5
    assert require_law(spec.form, "kinematic", "law", spec.model.dynamics_given) == "kinematic"
    with pytest.raises(SpecError) as err:
        require_law(spec.form, "adaptive", "--law", spec.model.dynamics_given)
    assert str(err.value).startswith("--law: the adaptive law needs the robot's dynamics")


def test_simulate_refuses_a_dynamic_law_without_dynamics():
    import chainsym
    spec = load_spec(SPECS / "tractor-trailer.yaml")
    with pytest.raises(SpecError) as err:
        chainsym.simulate(spec, law="robust")
    assert "model.dynamics" in str(err.value)


def test_dynamics_without_inertia_parameters_is_refused():
    text = (SPECS / "car-like.yaml").read_text().replace("  inertia_parameters: [m, J, Js]\n",
                                                          "")
    with pytest.raises(SpecError) as err:
        load_spec(text)
    assert str(err.value).startswith("model.inertia_parameters")
    assert "missing required key" in str(err.value)


@pytest.mark.slow
def test_kinematic_law_converges_on_the_tractor_trailer(gen_root, monkeypatch):
    import chainsym
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    res = chainsym.simulate(load_spec(SPECS / "tractor-trailer.yaml"), law="kinematic")
    s = res.summary.to_dict()
    assert s["complete"] and s["max_final_z_error"] < 0.1


@pytest.mark.slow
def test_a_cache_hit_does_not_search_again(build, monkeypatch):
    """The key hashes the spec (model.chained left out), so a hit never derives: the
    search is not run again, and the manifest records the transform found."""
    import chainsym.derivation.chained_search as search
    spec = load_spec(SPECS / "paper-unicycle-auto.yaml")
    first = build(spec)
    assert first.manifest.chained["origin"] == "found"
    assert first.manifest.chained["h1"] == "theta"

    def refuse(*args, **kwargs):
        raise AssertionError("the search ran on a cache hit")
    monkeypatch.setattr(search, "find_chained", refuse)
    again = build(spec)
    assert again.hit and again.path == first.path


def _two_trailers():
    return _spec("two-trailers", ["X", "Y", "theta", "phi", "theta1", "theta2"], ["u1", "u2"],
                 '{X: "u1*cos(theta)", Y: "u1*sin(theta)", theta: "u1*tan(phi)/l", '
                 'phi: "u2", theta1: "u1*sin(theta - theta1)/d1", '
                 'theta2: "u1*cos(theta - theta1)*sin(theta1 - theta2)/d2"}',
                 "{m: 1.0, l: 0.3, d1: 0.4, d2: 0.4}",
                 "{theta: [-0.5, 0.5], phi: [-0.8, 0.8], theta1: [-0.5, 0.5], "
                 "theta2: [-0.5, 0.5]}")


@pytest.mark.slow
def test_tractor_with_two_trailers_derivation_finishes():
    """n = 6: the whole chained derivation (input maps, chained-form check, phi, the
    bounded search for an inverse map) finishes, and its maps pass the independent check."""
    spec = _two_trailers()
    t0 = time.perf_counter()
    ct = derive_chained(spec.model)
    assert time.perf_counter() - t0 < 240.0
    assert ct.origin == "found" and ct.residual <= 1e-9
    assert ct.phi.is_zero_matrix
    assert _independent_check(spec.model, ct, samples=20) < 1e-6


@pytest.mark.slow
def test_tractor_with_two_trailers_transform():
    """n = 6: the search finds the last trailer's axle; checked on the search's own output."""
    spec = _two_trailers()
    found = find_chained(spec.model, budget=60.0)
    assert str(found.h1) == "X - d1*cos(theta1) - d2*cos(theta2)"
    assert found.growth == (2, 3, 4, 5, 6)
    u = sp.Matrix([sym("u1"), sym("u2")])
    S = sp.Matrix([[sp.diff(v, uu) for uu in u] for v in found.input])
    ct = type("Found", (), {"state_map": sp.Matrix(found.state), "S": S})
    assert _independent_check(spec.model, ct, samples=20) < 1e-6
