"""Whether an answer can be trusted: the closed loop's stiffness before and along
the run, the stop that names the step, the last finite state, one proposed step, --check-dt's
step-error estimate, the API's SimulationError and the unused settings."""

from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest

import chainsym
from chainsym.errors import ChainsymWarning, SimulationError, SpecError
from chainsym.model.limits import step_remainder
from conftest import PAPER, ROOT

CAR = ROOT / "specs" / "car-like.yaml"
#: the car-like robot made stiff: K2 / M~22 ~ 1e3 1/s and an adaptation mode of 5.6e3 rad/s
#: at t = 0 (docs/math.md, section 12), so dt = 1e-3 is beyond RK4's boundary from the start
STIFF = {"controller.K": [20, 20], "controller.eps": [0.1, 0.2], "simulation.dt": 1e-3,
         "simulation.t_final": 0.05, "simulation.record_every": 5}


def test_rk4_boundary_on_the_axes():
    from chainsym.runtime.closedloop import rk4_boundary
    b = rk4_boundary(np.array([-1 + 0j, 1j, -1j, 2 + 0j]))
    np.testing.assert_allclose(b[:3], [2.7853, 2.8284, 2.8284], atol=1e-4)
    assert b[3] == pytest.approx(b[1])          # growth is the closed loop's own


def test_every_warning_proposes_the_same_round_step():
    from chainsym.runtime.outcome import Advice, unify_steps
    adv = [Advice("stiffness", 3.0, 600.0, 0.00333), Advice("turn rate", 0.8, 80.0, 0.0025)]
    out, step = unify_steps(adv, 0.005, 20.0, extra=(0.0013,))
    assert step == 0.001 and {a.suggested_dt for a in out} == {0.001}
    assert all("--dt 0.001" in a.text for a in out)
    assert unify_steps(adv, 0.001, 20.0)[1] is None   # nothing below dt: no step proposed


def test_stiff_car_is_flagged_before_and_stopped_naming_the_step(build):
    """Done-when: the car-like robot with K = [20, 20], eps = [0.1, 0.2] at dt 1e-3 under the
    adaptive law is flagged before the run (agent, mode, a dt) and stopped with the step as
    the cause; the INCOMPLETE line, summary.json and trajectory.npz agree on where it
    stopped (the last finite state), and the warning and the fix propose one step."""
    from chainsym.runtime.outcome import StopKind
    spec = chainsym.load_spec(CAR).with_values(STIFF)
    art = build(spec, "vm")
    with pytest.warns(ChainsymWarning, match="closed loop of agent"):
        with pytest.raises(SimulationError) as info:
            chainsym.simulate(spec, "adaptive", backend="vm", artifact=art)
    err = info.value
    res = err.result
    assert res is not None and not res.complete and res.stop.kind is StopKind.STEP
    assert "the step is too large for the closed loop at t = " in str(err)
    assert re.search(r"agent c\d, mode adaptation", str(err))
    first = [a for a in res.advice if a.cause == "closed loop"]
    assert first and first[0].t == 0 and first[0].figure > first[0].boundary
    step = first[0].suggested_dt
    assert step < 1e-3 and step_remainder(0.05, step) is None
    assert f"dt={step:.6g}" in str(err)
    assert all(a.suggested_dt == step for a in res.advice if a.cause != "transient")
    # the last finite state is kept: beyond t = 0, finite, and where the summary says
    assert res.data["t"][-1] == res.summary.t_reached > 0
    assert np.all(np.isfinite(res.data["q"][-1]))
    cl = res.summary.to_dict()["stiffness"]["closed_loop"]
    assert cl["peak_dt_rho"] > cl["boundary"] and not cl["ok"] and "adaptation" in cl["mode"]
    assert set(res.summary.to_dict()["transient"]["c1"]) >= {"tau", "u", "beta_dot", "V_z",
                                                            "V_v", "V_a"}


def test_cli_stop_time_agrees_everywhere(build, gen_root, tmp_path, monkeypatch, capsys):
    import yaml
    from chainsym.cli import main
    doc = yaml.safe_load(CAR.read_text())
    doc["controller"].update(K=[20.0, 20.0], eps=[0.1, 0.2])
    path = tmp_path / "stiff.yaml"
    path.write_text(yaml.safe_dump(doc))
    build(chainsym.load_spec(path), "vm")
    monkeypatch.setenv("CHAINSYM_GENERATED", str(gen_root))
    out = tmp_path / "r"
    code = main(["simulate", str(path), "--law", "adaptive", "--dt", "1e-3", "--t-final",
                 "0.05", "--backend", "vm", "--no-plots", "--out", str(out)])
    cap = capsys.readouterr()
    assert code == 3
    t_line = float(re.search(r"INCOMPLETE: t = ([0-9.e-]+) s", cap.out).group(1))
    summary = json.loads((out / "summary.json").read_text())
    t_npz = float(np.load(out / "trajectory.npz")["t"][-1])
    assert t_line == summary["t_reached"] == t_npz > 0
    assert "the step is too large for the closed loop" in cap.err
    assert "Traceback" not in cap.err
    proposed = set(re.findall(r"--dt ([0-9.e-]+)", cap.err))
    assert len(proposed) == 1, cap.err


def test_check_dt_estimate_is_within_3x_of_the_step_error(paper_spec, build):
    """Done-when: on a kinematic run the Richardson estimate is within 3x of the true step
    error, measured against a run at dt/8 (at dt = 0.01 measured: estimate 0.0719, error
    0.0706)."""
    spec = paper_spec.with_values({"simulation.t_final": 2, "simulation.dt": 0.01,
                                   "simulation.record_every": 10})
    art = build(spec)
    res = chainsym.simulate(spec, "kinematic", artifact=art, check_dt=True)
    chk = res.summary.dt_check
    fine = spec.with_values({"simulation.dt": 0.01 / 8, "simulation.record_every": 80})
    ref = chainsym.simulate(fine, "kinematic", artifact=art)
    true = max(np.max(np.abs(res.data[k] - ref.data[k])) for k in chk["quantities"])
    assert true / 3 <= chk["max_error_estimate"] <= 3 * true
    assert set(chk["agents"]) == set(spec.agents.names) and chk["t_worst"] in res.data["t"]
    assert chk["rounding"]["sensitive"] is False
    assert res.summary.to_dict()["dt_check"] == chk


def test_a_diverging_api_run_raises_or_returns_with_warnings(paper_spec, build):
    """Done-when: the issue's silent case, the paper robot with eps = 0.2 under the adaptive
    law, raises SimulationError with the partial result; allow_incomplete returns it."""
    spec = paper_spec.with_values({"controller.eps": 0.2, "simulation.t_final": 10})
    art = build(spec)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(SimulationError) as info:
            chainsym.simulate(spec, law="adaptive", artifact=art)
    assert info.value.result is not None and not info.value.result.complete
    assert info.value.exit_status == 3
    with pytest.warns(ChainsymWarning):
        res = chainsym.simulate(spec, law="adaptive", artifact=art, allow_incomplete=True)
    assert not res.complete and res.summary.t_reached == res.data["t"][-1] > 0
    # the step it proposes completes the run
    dt = float(re.search(r"dt=([0-9.e-]+)", str(info.value)).group(1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert chainsym.simulate(spec.with_values({"simulation.t_final": 1}), law="adaptive",
                                 artifact=art, dt=dt).complete


def test_api_t_final_and_dt_keywords(paper_spec, build):
    spec = paper_spec
    res = chainsym.simulate(spec, "kinematic", artifact=build(spec), t_final=0.5, dt=0.005)
    assert res.summary.t_final == 0.5 and res.summary.dt == 0.005 and res.complete
    with pytest.raises(SpecError, match=r"^dt: .*does not divide.*give dt=0\.002"):
        chainsym.simulate(spec, "kinematic", artifact=build(spec), t_final=0.5, dt=0.003)


def test_unused_settings_are_named(paper_spec):
    """Done-when: a sweep over K under the kinematic law says K is unused (and refuses);
    with_values of such a field warns."""
    with pytest.raises(SpecError, match="controller.K is not used by the kinematic law"):
        chainsym.sweep(paper_spec, {"controller.K": [[20, 20], [50, 50]]}, law="kinematic")
    with pytest.warns(ChainsymWarning, match="controller.K is not used by the kinematic law"):
        paper_spec.with_values({"controller.K": [30, 30]})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paper_spec.with_values({"controller.eps": 0.4})          # used: no warning
    from chainsym.model.usage import unused_by
    assert [p for p, _ in unused_by(["controller.Gamma", "controller.gamma_a"], "robust")] \
        == ["controller.Gamma"]


def test_cli_sweep_refuses_an_unused_path(capsys):
    from chainsym.cli import main
    code = main(["sweep", str(PAPER), "--set", "controller.K=[20,20],[50,50]", "--law",
                 "kinematic"])
    err = capsys.readouterr().err
    assert code == 2 and "controller.K is not used by the kinematic law" in err
    assert "--allow-unused" in err and len(err.strip().splitlines()) == 1


def test_robust_boundary_layer_stiffness_is_flagged(paper_spec, build):
    """The issue's second case: a boundary layer of 20 is still stiff inside the layer
    (slope gamma_a |Y|^2 / phi): flagged before the run with that mode (measured on the
    paper robot at dt 1e-3: dt * rho = 529 at t = 0)."""
    spec = paper_spec.with_values({"controller.boundary_layer": 20,
                                   "simulation.t_final": 0.1})
    art = build(spec, "vm")
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        res = chainsym.simulate(spec, "robust", backend="vm", artifact=art,
                                allow_incomplete=True)
    adv = [a for a in res.advice if a.cause == "closed loop"]
    assert adv and adv[0].mode.startswith("boundary layer") and adv[0].figure > 100
    assert any("boundary layer" in str(w.message) for w in seen)


def test_check_dt_flags_the_sign_laws_rounding_sensitivity(paper_spec, build):
    """The robust law's sign(Y^T v~) starts at v~ = 0 (matched velocities): one ulp of the
    initial state moves the run as much as the step does (measured to t = 2: 0.43 against a
    step error estimate of 0.66); the kinematic law moves by ~1e-14."""
    spec = paper_spec.with_values({"simulation.t_final": 0.5})
    art = build(spec)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        res = chainsym.simulate(spec, "robust", artifact=art, check_dt=True)
    assert res.summary.dt_check["rounding"]["sensitive"] is True
    assert any(str(w.message).startswith("rounding:") for w in seen)


def test_unphysical_initial_demand_is_warned(build):
    """Limits of 1 N m against an initial demand of ~160 N m: a transient warning names the
    agent and the limit before the run."""
    import yaml
    doc = yaml.safe_load(PAPER.read_text())
    doc["model"]["input_limits"] = {"tau1": [-1, 1], "tau2": [-1, 1]}
    doc["simulation"].update(t_final=0.02, dt=1e-3, record_every=10)
    spec = chainsym.load_spec(yaml.safe_dump(doc))
    res = chainsym.simulate(spec, "adaptive", backend="vm", artifact=build(spec, "vm"),
                            allow_incomplete=True)
    demand = [w for w in res.warnings if "demands |tau|" in w]
    assert demand and "model.input_limits" in demand[0]
    assert res.summary.to_dict()["transient"]["r1"]["tau"] > 10
