"""Model classes beyond the paper's robot: the car-like robot (n = 4, tan-based transform,
a model.domain), the unicycle with the tan transform, gravity on an incline, the slipping
robot's own force (model.dynamics.disturbance_force), and the scale-aware checks."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from chainsym.derivation.derive import derive
from chainsym.errors import SpecError
from chainsym.runtime.simulate import simulate
from chainsym.specfile import load_spec, load_spec_text
from conftest import ROOT
from reference.simulate import simulate as simulate_reference

SPECS = ROOT / "specs"
CAR = SPECS / "car-like.yaml"
SLIP = SPECS / "paper-unicycle-slip.yaml"
CATALOGUE = ROOT / "tests" / "catalogue"

#: the car's chained input v2 written three ways: with tan, with sin/cos only, with 1 + tan^2
CAR_FORMS = {
    "tan": None,
    "sincos": ('["X", "sin(phi)/(l*cos(phi)*cos(theta)**3)", "sin(theta)/cos(theta)", "Y"]',
               '["cos(theta)*u1", "u2/(l*cos(theta)**3*cos(phi)**2) + '
               '3*sin(theta)*sin(phi)**2*u1/(l**2*cos(theta)**4*cos(phi)**2)"]'),
    "one-plus-tan2": ('["X", "tan(phi)/(l*cos(theta)**3)", "tan(theta)", "Y"]',
                      '["cos(theta)*u1", "u2*(1 + tan(phi)**2)/(l*cos(theta)**3) + '
                      '3*sin(theta)*tan(phi)**2*u1/(l**2*cos(theta)**4)"]'),
}


def _car_text(form: str = "tan", domain: bool = True) -> str:
    text = CAR.read_text()
    if CAR_FORMS[form] is not None:
        state, inp = CAR_FORMS[form]
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if line.strip().startswith("state:"):
                lines[i] = f"    state: {state}"
            elif line.strip().startswith("input: [\"cos(theta)*u1\""):
                lines[i] = f"    input: {inp}"
        text = "\n".join(lines) + "\n"
    if not domain:
        text = "\n".join(l for l in text.splitlines() if not l.strip().startswith("domain:"))
    return text


@pytest.mark.slow
@pytest.mark.parametrize("form", list(CAR_FORMS))
def test_car_checks_pass_in_every_form(form):
    d = derive(load_spec_text(_car_text(form)))
    assert d.passed, [(c.name, c.figure) for c in d.checks if not c.passed]
    names = {c.name: c for c in d.checks}
    assert names["Property 1 (dM~/dt - 2C~ skew)"].passed
    assert d.chained.residual <= 1e-9


@pytest.mark.slow
def test_car_without_domain_passes_check_and_kinematic_runs(build):
    spec = load_spec_text(_car_text(domain=False)).with_simulation(t_final=1.0)
    assert spec.model.domain == ()
    assert derive(spec).passed
    res = simulate(spec, "kinematic", artifact=build(spec))
    assert res.complete, res.reason


@pytest.mark.parametrize("law", ["kinematic", "adaptive", "robust"])
@pytest.mark.slow
def test_car_laws_complete_with_domain(build, law):
    spec = load_spec(CAR).with_simulation(t_final=2.0)
    res = simulate(spec, law, artifact=build(spec))
    assert res.complete, res.reason
    ez = np.linalg.norm(res.data["z"] - res.data["xd"][:, None, :], axis=2)
    assert ez[-1].max() < ez[0].max()


def test_domain_restricts_invertibility_sampling():
    """The tan-based unicycle's B~ has a cos(theta)^2 pole at theta = pi/2: refused when
    sampled over [-2, 2], accepted inside model.domain."""
    text = (SPECS / "unicycle-tan.yaml").read_text()
    inside = {c.name: c for c in derive(load_spec_text(text), transversality=False).checks}
    assert inside["B~, M~ invertible"].passed
    wide = text.replace("domain: {theta: [-1.4, 1.4]}", "domain: {theta: [-2.0, 2.0]}")
    outside = {c.name: c for c in derive(load_spec_text(wide), transversality=False).checks}
    assert not outside["B~, M~ invertible"].passed


def test_agent_outside_domain_is_a_spec_error():
    text = _car_text().replace("q0: [-1.0, 0.5, 0.2, 0.0]", "q0: [-1.0, 0.5, 1.5, 0.0]")
    with pytest.raises(SpecError) as exc:
        load_spec_text(text)
    msg = str(exc.value)
    assert "c1" in msg and "theta = 1.5" in msg and "team.agents[0].q0[2]" in msg


def test_singular_model_inside_domain_says_where():
    """A domain that crosses theta = pi/2, where the tan transform's B~ has a pole: the
    invertibility check fails and names two states between which det B~ changes sign."""
    text = (SPECS / "unicycle-tan.yaml").read_text().replace(
        "domain: {theta: [-1.4, 1.4]}", "domain: {theta: [-1.4, 1.7]}")
    d = derive(load_spec_text(text), transversality=False)
    inv = {c.name: c for c in d.checks}["B~, M~ invertible"]
    assert not inv.passed
    assert "changes sign between" in inv.detail and "theta = 1." in inv.detail


# ---- the chained closed loop against a form-B run of the same chained system --------------

def _car_straight(dt: float) -> str:
    text = _car_text().replace('velocities: {u1: "0.5", u2: "-0.3*sin(t)"}',
                               'velocities: {u1: "0.5", u2: "0"}')
    text = text.replace("  q0: [0.0, 0.0, 0.0, 0.3]", "  q0: [0.0, 0.0, 0.0, 0.0]")
    text = text.replace("  dt: 1.0e-4", f"  dt: {dt!r}").replace("t_final: 5.0", "t_final: 1.0")
    return text.replace("  law: kinematic", "  law: kinematic\n  delta: [0.6, 0.2, 0.2, 0.2]")


def _formb_of(car_text: str) -> str:
    car = yaml.safe_load(car_text)
    from chainsym.specfile import load_spec_text as _l
    spec = _l(car_text)
    import sympy as sp
    from chainsym.model.symbols import sym
    fixed = {sym(p): v for p, v in spec.model.parameters}
    agents = []
    for a in spec.agents:
        sub = dict(zip((sym(q) for q in spec.model.configuration), a.init)) | fixed
        x0 = [float(sp.sympify(c).subs(sub)) for c in spec.model.chained_state]
        agents.append({"name": a.name, "x0": x0})
    doc = {"format": "chainsym/1", "name": "car-chained", "model": {"chained_form": {"n": 4}},
           "team": {"agents": agents}, "graph": car["graph"],
           "leader": {"x0": [0.0, 0.0, 0.0, 0.0], "velocities": {"v1": "0.5", "v2": "0"}},
           "controller": {"law": "kinematic", "eps": car["controller"]["eps"], "gamma": "auto",
                          "delta": [0.6, 0.2, 0.2, 0.2],
                          "smoothing": car["controller"]["smoothing"]},
           "simulation": {k: car["simulation"][k] for k in ("t_final", "dt", "record_every")}}
    return yaml.safe_dump(doc)


@pytest.mark.slow
def test_car_chained_trajectory_matches_form_b(build):
    """The car's kinematic closed loop integrated in q (form A) and the same chained system
    integrated in x (form B): they differ by RK4's discretisation error, which falls by
    about 2^4 when the step is halved."""
    gaps = []
    for dt in (2e-3, 1e-3):
        a = load_spec_text(_car_straight(dt))
        b = load_spec_text(_formb_of(_car_straight(dt)))
        ra = simulate(a, "kinematic", artifact=build(a))
        rb = simulate(b, "kinematic", artifact=build(b))
        assert ra.complete and rb.complete
        np.testing.assert_allclose(ra.data["xd"], rb.data["xd"], atol=1e-9)
        gaps.append(float(np.max(np.abs(ra.data["x"] - rb.data["x"]))))
    assert gaps[1] < 1e-4, gaps             # 1.9e-5 at dt = 1e-3
    assert gaps[1] < gaps[0] / 12, gaps     # RK4: a ratio of about 16


# ---- the slip's own force ----------------------------------------------------------------

@pytest.mark.parametrize("law, backend", [("adaptive", "compiled"), ("robust", "compiled"),
                                          ("adaptive", "vm")])
@pytest.mark.slow
def test_slip_force_matches_independent_reference(build, law, backend):
    spec = load_spec(SLIP).with_simulation(t_final=0.3, dt=1e-3, record_every=10,
                                           initial_velocity="rest")
    spec_dict = yaml.safe_load(SLIP.read_text())
    spec_dict["simulation"]["initial_velocity"] = "rest"
    ours = simulate(spec, law, artifact=build(spec, backend))
    ref = simulate_reference(spec_dict, law, 0.3, 1e-3, record_every=10)
    assert ours.complete
    for k in ("x", "z", "u", "tau"):
        scale = max(1.0, float(np.max(np.abs(ref[k]))))
        assert np.max(np.abs(ours.data[k] - ref[k])) / scale < 1e-8, k
    # the force matters: without it the reference's velocities differ
    spec_dict["model"]["dynamics"].pop("disturbance_force")
    ideal = simulate_reference(spec_dict, law, 0.3, 1e-3, record_every=10)
    assert np.max(np.abs(ideal["u"] - ref["u"])) > 1e-6


def test_slip_check_reports_sup_beside_rho(capsys):
    from chainsym import cli
    text = SLIP.read_text().replace("disturbance_bound: 6.0", "disturbance_bound: 1.0")
    import pathlib
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        p = pathlib.Path(tmp) / "s.yaml"
        p.write_text(text)
        assert cli.main(["check", str(p)]) == 0
    out = capsys.readouterr()
    assert "sup |d~| =" in out.out and "rho = 1" in out.out
    assert "warning: rho = 1 is smaller than sup |d~|" in out.err


# ---- scale ---------------------------------------------------------------------------------

def _scaled(text: str, factor: float, names) -> str:
    spec = load_spec_text(text)
    for p, v in spec.model.parameters:
        if p in names:
            text = text.replace(f"{p}: {v}", f"{p}: {v * factor!r}", 1)
    return text


def test_correct_model_passes_at_scale_1e3():
    car = _scaled(CAR.read_text(), 1e3, {"m", "J", "Js"})
    d = derive(load_spec_text(car), transversality=False)
    assert load_spec_text(car).model.parameters[0][1] == 4000.0
    assert d.passed, [(c.name, c.figure) for c in d.checks if not c.passed]
    uni = _scaled((SPECS / "paper-unicycle.yaml").read_text(), 1e3, {"m", "I", "R", "L"})
    assert derive(load_spec_text(uni), transversality=False).passed


def test_wrong_model_still_refused_at_scale_1e3():
    text = "\n".join((CATALOGUE / "34-not-chained-form.yaml").read_text().splitlines()[1:])
    with pytest.raises(SpecError, match="not of chained form"):
        derive(load_spec_text(_scaled(text, 1e3, {"m", "I", "R", "L"})))


# ---- model.domain at run time --------------------------------------------------------------

def _tight_domain_car():
    text = _car_text().replace("theta: [-1.4, 1.4]", "theta: [-0.8, 1.4]")
    return load_spec_text(text).with_simulation(t_final=0.5)


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["compiled", "vm"])
def test_leaving_the_domain_stops_the_run(build, backend):
    """c2's heading passes -0.8 at t ~ 0.15 s: the run stops there, naming the agent, the
    variable and the time, with the data up to the last sample inside."""
    spec = _tight_domain_car()
    res = simulate(spec, "kinematic", artifact=build(spec, backend))
    assert not res.complete
    assert res.stop.kind.value == "left the model's domain"
    assert res.stop.agent == "c2"
    assert 0.1 < res.stop.t < 0.2
    assert "theta = -0.80" in res.reason and "[-0.8, 1.4]" in res.reason
    assert res.data["t"][-1] <= res.stop.t
    assert np.all(res.data["q"][:, :, 2] >= -0.8)


@pytest.mark.slow
def test_domain_stop_same_in_both_backends(build):
    spec = _tight_domain_car()
    a = simulate(spec, "kinematic", artifact=build(spec, "compiled"))
    b = simulate(spec, "kinematic", artifact=build(spec, "vm"))
    assert a.stop == b.stop
    np.testing.assert_allclose(a.data["q"], b.data["q"], rtol=0, atol=1e-12)


@pytest.mark.slow
def test_domain_stop_exits_3(tmp_path):
    import subprocess
    import sys
    import os
    text = _car_text().replace("theta: [-1.4, 1.4]", "theta: [-0.8, 1.4]").replace(
        "t_final: 5.0", "t_final: 0.5")
    p = tmp_path / "car.yaml"
    p.write_text(text)
    env = dict(os.environ, CHAINSYM_GENERATED=str(tmp_path / "gen"),
               PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "chainsym", "simulate", str(p), "--no-plots",
                        "--out", str(tmp_path / "out")], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 3, r.stderr
    lines = [l for l in r.stderr.splitlines() if l.startswith("chainsym:")]
    assert len(lines) == 1 and "agent c2 left the model's domain at t = 0.1" in lines[0]
    assert "Traceback" not in r.stderr
    assert (tmp_path / "out" / "summary.json").exists()


# ---- beta' over the whole run ----------------------------------------------------------------

def test_max_beta_step_in_summary(paper_spec, build):
    spec = paper_spec.with_simulation(t_final=2.0)
    res = simulate(spec, "kinematic", artifact=build(spec))
    step = res.summary.to_dict()["max_beta_step"]
    assert 0 < step < 1.0
    # at least as large as the steps between recorded samples
    db = np.abs(np.diff(res.data["beta"], axis=0)).max() / spec.simulation.record_every
    assert step >= 0.5 * db


@pytest.mark.slow
def test_late_beta_transient_is_warned(build):
    """eps (0.1, 0.2) and dt 1e-3 on the car: beta' is modest at t = 0 and far beyond 1 rad
    per step later; the warning gives the time."""
    text = _car_text().replace("eps: [0.3, 0.6]", "eps: [0.1, 0.2]").replace(
        "dt: 1.0e-4", "dt: 1.0e-3").replace("t_final: 5.0", "t_final: 0.5")
    spec = load_spec_text(text)
    res = simulate(spec, "kinematic", artifact=build(spec))
    s = res.summary.to_dict()
    assert s["max_beta_step"] > 1.0
    late = [w for w in s["warnings"] if "beta' reaches" in w]
    assert late and " at t = " in late[0]


@pytest.mark.slow
def test_domain_stop_same_with_two_threads(build):
    """300 agents (the driver's threads start at 256): the domain stop is the same step,
    agent and state with 1 and 2 threads."""
    text = _car_text().replace("theta: [-1.4, 1.4]", "theta: [-0.8, 1.4]")
    doc = yaml.safe_load(text)
    doc["team"] = {"count": 300, "initial": {"seed": 3, "box": [[-1.0, 1.0], [-1.0, 1.0],
                                                                 [-0.3, 0.3], [-0.1, 0.1]]}}
    doc["graph"] = {"edges": [[f"r{i}", f"r{i + 1}"] for i in range(1, 300)],
                    "leader": {"r1": 1.0}}
    doc["simulation"]["t_final"] = 0.5
    spec = load_spec_text(yaml.safe_dump(doc))
    art = build(spec)
    a = simulate(spec, "kinematic", artifact=art, threads=1)
    b = simulate(spec, "kinematic", artifact=art, threads=2)
    assert a.stop == b.stop
    assert a.stop.kind.value == "left the model's domain", a.reason
    np.testing.assert_array_equal(a.data["q"], b.data["q"])
