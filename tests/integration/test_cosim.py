"""chainsym cosim: the MuJoCo fleet answers torques as chainsym's model says, the command
writes a results folder like simulate's whose summary says honestly how the controller
fared, and the plant block is validated. Skips, saying so, only when mujoco does not
import (make setup installs it: the cosim extra)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import PAPER, ROOT

os.environ.setdefault("MUJOCO_GL", "egl")      # off-screen frames, as chainsym cosim sets it
mujoco = pytest.importorskip("mujoco", reason="mujoco is not installed (pip install "
                                              "'chainsym[cosim]'; make setup does)")


#: the paper team in a regime its robots can follow (README, "On MuJoCo"): eps 1.0, the
#: robots at half the paper's distances from the leader, from rest, the torques limited to
#: 1.5 N m (below every robot's traction at friction 0.8, 1.57 .. 2.35 N m), delta fixed at
#: its value over the paper's 20 s (auto would shrink it with a shorter run)
FEASIBLE = {"controller.eps": 1.0, "simulation.initial_velocity": "rest",
            "model.input_limits": {"tau1": [-1.5, 1.5], "tau2": [-1.5, 1.5]},
            "team.agents.r1.q0": [-0.5, 0.25, 0.3], "team.agents.r2.q0": [0.4, -0.45, -0.4],
            "team.agents.r3.q0": [0.6, 0.5, 0.6], "team.agents.r4.q0": [-0.3, -0.6, -0.2],
            "team.agents.r5.q0": [0.15, 0.7, 0.1], "controller.law": "adaptive",
            "controller.delta": [0.7215, 1.4, 1.12]}


def _spec(extra: str = ""):
    import chainsym
    return chainsym.load_spec(PAPER.read_text() + "\nplant: {mujoco: {friction: 0.8}}\n"
                              + extra)


def test_the_mujoco_robot_answers_torques_as_the_model_says():
    """m u1' = (tau1 + tau2) / R and I u2' = L (tau1 - tau2) / R with the spec's own
    parameters of each robot (the template's wheels carry 1 % of the mass each)."""
    from chainsym.cosim.plant import MujocoFleet
    spec = _spec()
    q0 = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])
    fleet = MujocoFleet(spec, q0, np.zeros((5, 2)), 1e-3)
    mass, inertia, R, L = spec.agents.parameters.T
    for tau, k in ((np.array([0.4, 0.4]), 0), (np.array([0.3, -0.3]), 1)):
        fleet.place(q0, None)
        for _ in range(100):
            fleet.apply(np.tile(tau, (5, 1)))
            assert fleet.advance()
        _, u = fleet.measure()
        want = (0.1 * (tau[0] + tau[1]) / (R * mass) if k == 0 else
                0.1 * L * (tau[0] - tau[1]) / (R * inertia))
        np.testing.assert_allclose(u[:, k], want, rtol=0.03)
        assert np.abs(u[:, 1 - k]).max() < 1e-3 * np.abs(want).max() + 1e-9
        assert np.abs(fleet.slip()[:, 0]).max() < 1e-3


def test_the_mujoco_robot_rolls_without_slip_below_its_traction():
    """A torque under the traction mu (m g / 2) R, reversed every 0.2 s, keeps the wheels
    rolling (the chassis' mass sits at the floor, so wheel torques do not pitch it onto a
    caster and lift the wheels); above the traction they spin."""
    from chainsym.cosim.plant import MujocoFleet
    spec = _spec()
    q0 = np.column_stack([3.0 * np.arange(5.0), np.zeros(5), np.zeros(5)])
    fleet = MujocoFleet(spec, q0, np.zeros((5, 2)), 1e-3)
    mass, _, R, _ = spec.agents.parameters.T
    traction = 0.8 * mass * 9.81 / 2 * R                    # 1.57 .. 2.35 N m
    worst = {}
    for share in (0.75, 1.5):
        fleet.place(q0, None)
        worst[share] = np.zeros(5)
        for k in range(600):
            sign = 1.0 if (k // 200) % 2 == 0 else -1.0
            fleet.apply(sign * share * np.column_stack([traction, traction]))
            assert fleet.advance()
            worst[share] = np.maximum(worst[share], np.abs(fleet.slip()[:, 1:]).max(axis=1))
        assert np.all(np.isfinite(fleet.measure()[0]))
    assert worst[0.75].max() < 0.25, worst[0.75]          # rolling (contact creep only)
    assert worst[1.5].min() > 5.0, worst[1.5]              # spinning


@pytest.mark.slow
def test_cosim_writes_a_results_folder_and_says_what_failed(tmp_path, gen_root):
    out = tmp_path / "mj"
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen_root), MUJOCO_GL="egl")
    r = subprocess.run([sys.executable, "-m", "chainsym", "cosim", str(PAPER), "--plant",
                        "mujoco", "--law", "adaptive", "--t-final", "0.3", "--out", str(out)],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=600)
    assert r.returncode in (0, 3), r.stderr
    assert "wrote" in r.stdout and "largest chained error" in r.stdout
    with np.load(out / "trajectory.npz") as d:
        for key in ("t", "q", "u", "tau", "x", "z", "xd", "beta", "a_hat", "slip"):
            assert key in d.files, key
        assert d["q"].shape[1:] == (5, 3) and d["tau"].shape[1:] == (5, 2)
    doc = json.loads((out / "summary.json").read_text())
    c = doc["cosim"]
    assert c["engine"].startswith("mujoco") and c["friction"] == 0.8
    assert set(c["agents"]) == {"r1", "r2", "r3", "r4", "r5"}
    for fig in ("peak_torque", "peak_torque_reference", "traction_torque",
                "peak_lateral_slip", "final_x_error_reference"):
        assert fig in c["agents"]["r1"]
    # the paper team's law asks hundreds of N m per wheel; 0.8 passes about 2 N m on
    assert any("friction 0.8" in t for t in c["assumptions_failed"])
    assert all(t in doc["warnings"] for t in c["assumptions_failed"])
    assert (out / "paths.png").is_file()
    a = subprocess.run([sys.executable, "-m", "chainsym", "animate", str(out), "--frames", "4",
                        "--out", str(tmp_path / "a.gif")], capture_output=True, text=True,
                       env=env, timeout=300)
    assert a.returncode == 0, a.stderr
    assert (tmp_path / "a.gif").stat().st_size > 0


def test_the_plant_block_is_validated():
    from chainsym.errors import SpecError
    spec = _spec()
    assert spec.plant.mujoco.friction == 0.8 and spec.plant.mujoco.substeps == 2
    import chainsym
    base = PAPER.read_text()
    with pytest.raises(SpecError, match=r"^plant\.mujoco\.frict .*did you mean 'friction'"):
        chainsym.load_spec(base + "\nplant: {mujoco: {frict: 0.8}}\n")
    with pytest.raises(SpecError, match=r"^plant\.mujoco\.friction"):
        chainsym.load_spec(base + "\nplant: {mujoco: {friction: 0}}\n")
    with pytest.raises(SpecError, match=r"^plant\.bullet"):
        chainsym.load_spec(base + "\nplant: {bullet: {}}\n")
    assert chainsym.load_spec(PAPER).plant is None


def test_cosim_refuses_what_it_cannot_run(tmp_path):
    from chainsym.cosim.plant import check_supported
    from chainsym.errors import SpecError
    import chainsym
    with pytest.raises(SpecError, match="^--law: the MuJoCo robots are torque-driven"):
        check_supported(_spec(), "kinematic")
    with pytest.raises(SpecError, match="^plant.mujoco: chainsym cosim runs planar"):
        check_supported(chainsym.load_spec(ROOT / "specs" / "chained4.yaml"), "kinematic")


def test_the_paper_command_says_why_it_cannot_track(tmp_path, gen_root):
    """The paper spec as it is: its adaptive law asks hundreds of N m from the first period,
    the wheels spin and the run stops; the summary says so, the exit status is 3."""
    out = tmp_path / "mj"
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen_root), MUJOCO_GL="egl")
    r = subprocess.run([sys.executable, "-m", "chainsym", "cosim", str(PAPER), "--plant",
                        "mujoco", "--law", "adaptive", "--t-final", "0.08", "--out", str(out),
                        "--no-plots"], capture_output=True, text=True, cwd=tmp_path, env=env,
                       timeout=600)
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr and "does not track" in r.stdout
    c = json.loads((out / "summary.json").read_text())["cosim"]
    assert not c["complete"] and not c["tracks"]
    fails = " ".join(c["assumptions_failed"])
    assert "stopped early" in fails and "friction 0.8" in fails and "wheels spin" in fails
    peak = max(a["peak_torque_reference"] for a in c["agents"].values())
    assert peak > 100 * max(a["traction_torque"] for a in c["agents"].values())


def test_the_cosim_loop_on_chainsyms_model_follows_simulate_to_the_holds_order(tmp_path,
                                                                            gen_root):
    """--plant model: the same loop on chainsym's own robot model. At 5 kHz the held law
    follows simulate over the first 30 ms (O(dt)); at the paper's own 1 kHz the hold loses
    the paper team's transient (what MuJoCo then meets too)."""
    import chainsym
    from chainsym.cosim import cosim
    from chainsym.artifacts.cache import generate
    TMP = tmp_path
    gaps = {}
    for dt in (2e-4, 1e-4):
        spec = chainsym.load_spec(PAPER).with_simulation(t_final=0.03, dt=dt, record_every=1)
        art = generate(spec, root=gen_root)
        r = cosim(spec, "adaptive", out=TMP / f"model-{dt:g}", artifact=art,
                  plots=False, plant="model")
        ref = chainsym.simulate(spec, "adaptive", artifact=art).data
        assert r["summary"]["cosim"]["complete"]
        gaps[dt] = float(np.abs(r["data"]["q"] - ref["q"]).max())
    assert gaps[2e-4] < 0.02 and 1.6 < gaps[2e-4] / gaps[1e-4] < 3.5, gaps
    spec = chainsym.load_spec(PAPER).with_simulation(t_final=0.12, dt=1e-3, record_every=1)
    r = cosim(spec, "adaptive", out=TMP / "model-1ms", artifact=generate(spec, root=gen_root),
              plots=False, plant="model")
    c = r["summary"]["cosim"]
    assert not c["complete"] and "non-finite" in c["assumptions_failed"][0]


def test_low_friction_is_reported_as_a_failed_assumption(tmp_path, gen_root):
    """At friction 0.05 a wheel passes on about 0.12 N m: the 1.5 N m the law asks spin the
    wheels, and the summary says both."""
    import chainsym
    from chainsym.cosim import cosim
    from chainsym.artifacts.cache import generate
    spec = chainsym.load_spec(PAPER.read_text() + "\nplant: {mujoco: {friction: 0.05}}\n")
    spec = spec.with_values({**FEASIBLE, "simulation.t_final": 0.4})
    r = cosim(spec, "adaptive", out=tmp_path / "low", artifact=generate(spec, root=gen_root),
              plots=False)
    c = r["summary"]["cosim"]
    assert c["friction"] == 0.05 and c["complete"]
    fails = " ".join(c["assumptions_failed"])
    assert "more than the 0.123 N m the contact can pass on at friction 0.05" in fails, fails
    assert "wheels spin" in fails
    assert max(a["peak_longitudinal_slip"] for a in c["agents"].values()) > 0.5
    assert all(t in r["summary"]["warnings"] for t in c["assumptions_failed"])


def test_bad_set_values_are_spec_errors(tmp_path, gen_root):
    from conftest import cli, cli_env, one_line
    env = cli_env(gen_root)
    r = cli("cosim", PAPER, "--set", "controller.eps", "--out", tmp_path / "x", env=env)
    assert r.returncode == 2
    assert one_line(r.stderr).startswith("chainsym: spec error: --set: expected PATH=VALUE")
    r = cli("cosim", PAPER, "--set", "controller.epsilon=1", "--out", tmp_path / "x", env=env)
    assert r.returncode == 2 and "controller.epsilon" in one_line(r.stderr)


@pytest.mark.slow
def test_the_paper_team_tracks_on_mujoco_where_its_robots_can_follow(tmp_path, gen_root):
    """FEASIBLE over 6 s at the spec's 1 kHz: the torques stay within the motors' 1.5 N m
    (below the traction), the wheels roll, and z - x_d falls from 1.49 to below 0.2, as on
    chainsym's own plant; the frame and the animation are written."""
    import chainsym
    from chainsym.cosim import cosim
    from chainsym.artifacts.cache import generate
    spec = _spec().with_values({**FEASIBLE, "simulation.t_final": 6.0})
    r = cosim(spec, "adaptive", out=tmp_path / "mj", artifact=generate(spec, root=gen_root))
    c = r["summary"]["cosim"]
    assert c["complete"] and c["tracks"], c["assumptions_failed"]
    assert c["z_error"]["initial"] > 1.0 and c["z_error"]["final"] < 0.2, c["z_error"]
    assert c["z_error"]["final_reference"] < 0.2
    for a in c["agents"].values():
        assert a["peak_torque"] <= 1.5 + 1e-9 and a["traction_torque"] > 1.5
        assert a["peak_lateral_slip"] < 0.05 and a["peak_longitudinal_slip"] < 0.5
    assert c["assumptions_failed"] == []
    assert (tmp_path / "mj" / "paths.png").is_file()
    env = dict(os.environ, CHAINSYM_GENERATED=str(gen_root), MUJOCO_GL="egl")
    a = subprocess.run([sys.executable, "-m", "chainsym", "animate", str(tmp_path / "mj"),
                        "--frames", "4", "--out", str(tmp_path / "a.gif")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert a.returncode == 0, a.stderr


def test_mujoco_and_chainsyms_model_agree_in_the_loop(tmp_path, gen_root):
    """FEASIBLE over 0.5 s: the same loop on MuJoCo and on chainsym's model of the robot
    gives the same poses and velocities to the template's 1 % wheel masses and the contact's
    creep (measured q, u, signs and the torque mapping agree in closed loop)."""
    from chainsym.cosim import cosim
    from chainsym.artifacts.cache import generate
    spec = _spec().with_values({**FEASIBLE, "simulation.t_final": 0.5,
                                "simulation.record_every": 10})
    art = generate(spec, root=gen_root)
    runs = {p: cosim(spec, "adaptive", out=tmp_path / p, artifact=art, plots=False,
                     plant=p)["data"] for p in ("mujoco", "model")}
    mj, mo = runs["mujoco"], runs["model"]
    assert mj["q"].shape == mo["q"].shape and len(mj["t"]) == 51
    moved = float(np.abs(mo["q"][-1] - mo["q"][0]).max())
    assert moved > 0.05                                       # the robots did move
    assert float(np.abs(mj["q"] - mo["q"]).max()) < 0.02 * moved       # 0.5 % measured
    assert float(np.abs(mj["u"] - mo["u"]).max()) < 0.03 * float(np.abs(mo["u"]).max())
