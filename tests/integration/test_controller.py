"""chainsym.controller: a plant written here (SciPy's solve_ivp of the model in
tests/reference, the inputs held over each period) driven by the Controller tracks as
chainsym.simulate does, the difference shrinking with the period (a zero-order hold: O(dt));
the per-agent form gives the team form's numbers; the contract's errors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from reference.plant import robot_kinematics


def _plant(spec, law):
    """The model's right-hand side with the input held: form A the paper robot (slip
    P = 0.2 sin t, M = diag(m, I), B = [[1/R, 1/R], [L/R, -L/R]], each agent's own
    parameters), form B the chained system of specs/chained4.yaml with its phi3."""
    m = spec.m
    if spec.form == "B":
        def rhs(t, y, v):
            X = y.reshape(m, 4)
            return np.stack([v[:, 0], v[:, 1], v[:, 0] * X[:, 1] + 0.1 * np.sin(t) * X[:, 1],
                             v[:, 0] * X[:, 2]], 1).ravel()
        return rhs
    mass, inertia, R, L = spec.agents.parameters.T

    def rhs(t, y, inp):
        q = y[:3 * m].reshape(m, 3)
        u = inp if law == "kinematic" else y[3 * m:].reshape(m, 2)
        dq = robot_kinematics(q, u, 0.2 * np.sin(t)).ravel()
        if law == "kinematic":
            return dq
        du = np.stack([(inp[:, 0] + inp[:, 1]) / (R * mass),
                       L * (inp[:, 0] - inp[:, 1]) / (R * inertia)], 1)
        return np.concatenate([dq, du.ravel()])
    return rhs


def _drive(spec, law, build, t_final, dt):
    """max over [0, t_final] of |q_plant - q_simulate| with the plant driven at period dt."""
    import chainsym
    spec = spec.with_simulation(t_final=t_final, dt=dt, record_every=1)
    art = build(spec)
    ref = chainsym.simulate(spec, law, artifact=art).data
    ctrl = chainsym.controller(spec, law, artifact=art)
    key = "q" if spec.form == "A" else "x"
    q0 = ref[key][0]
    dyn = law != "kinematic"
    y = np.concatenate([q0.ravel()] + ([ref["u"][0].ravel()] if dyn else []))
    rhs = _plant(spec, law)
    worst = 0.0
    for k in range(int(round(t_final / dt))):
        q = y[:q0.size].reshape(q0.shape)
        inp = ctrl.step(k * dt, q, y[q0.size:].reshape(-1, 2) if dyn else None)
        y = solve_ivp(rhs, (k * dt, (k + 1) * dt), y, args=(inp,), method="DOP853",
                      rtol=1e-10, atol=1e-12).y[:, -1]
        worst = max(worst, float(np.abs(y[:q0.size].reshape(q0.shape) - ref[key][k + 1]).max()))
    return worst


# The bound's constant is the transient's: the paper team starts at velocities up to 45 m/s
# and torques of 1.5 kN m (eta' of order 1e4), form B at chained inputs up to 100. The
# dynamic laws are taken at 5 kHz: at the spec's 1 kHz the held torques of that transient
# destabilise the paper team by t = 0.09 s (README, "Use the controller outside chainsym").
@pytest.mark.parametrize("which, law, t_final, dt, bound", [
    ("paper", "kinematic", 0.1, 1e-3, 0.1),
    pytest.param("chained4", "kinematic", 0.05, 1e-3, 0.25, marks=pytest.mark.slow),
    ("paper", "adaptive", 0.03, 2e-4, 0.02),
    pytest.param("paper", "robust", 0.03, 2e-4, 0.02, marks=pytest.mark.slow)])
def test_a_held_plant_tracks_as_simulate_does_to_the_holds_order(which, law, t_final, dt,
                                                                  bound, paper_spec,
                                                                  chained4_spec, build):
    spec = paper_spec if which == "paper" else chained4_spec
    e1 = _drive(spec, law, build, t_final, dt)
    e2 = _drive(spec, law, build, t_final, dt / 2)
    # halving the period at least halves the difference (first order, or better while the
    # transient's higher-order terms still count)
    assert 1.7 < e1 / e2 < 3.5, (e1, e2)
    assert e1 < bound, e1


@pytest.mark.parametrize("law", ["kinematic", "adaptive", "robust"])
def test_the_per_agent_form_gives_the_team_forms_numbers(law, paper_spec, build):
    import chainsym
    spec = paper_spec.with_simulation(t_final=0.02, record_every=1)
    art = build(spec)
    ref = chainsym.simulate(spec, law, artifact=art).data
    ctrl = chainsym.controller(spec, law, artifact=art)
    agents = [ctrl.agent(j) for j in range(spec.m)]
    dyn = law != "kinematic"
    for k in range(10):
        t = k * ctrl.period
        q, u = ref["q"][k], (ref["u"][k] if dyn else None)
        team = ctrl.step(t, q, u)
        z = np.array([a.message(t, q[j], u[j] if dyn else None)
                      for j, a in enumerate(agents)])
        np.testing.assert_allclose(z, ctrl.state.z, rtol=0, atol=1e-12)
        heard = [z[a.neighbours] for a in agents]
        zd = (np.array([a.message_dot(t, q[j], u[j], heard[j]) for j, a in enumerate(agents)])
              if dyn else None)
        one = np.array([a.step(t, q[j], u[j] if dyn else None, heard[j],
                               zd[a.neighbours] if dyn else None)
                        for j, a in enumerate(agents)])
        np.testing.assert_allclose(one, team, rtol=1e-12, atol=1e-9)
        if dyn:
            np.testing.assert_allclose(zd, ctrl.state.z_dot, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(np.array([a.beta for a in agents]), ctrl.state.beta,
                               rtol=1e-12, atol=1e-12)


def test_the_first_input_is_simulates_and_the_contract_holds(paper_spec, build):
    import chainsym
    from chainsym.errors import SimulationError, SpecError
    spec = paper_spec.with_simulation(t_final=0.01, record_every=1)
    art = build(spec)
    ref = chainsym.simulate(spec, "adaptive", artifact=art).data
    ctrl = chainsym.controller(spec, "adaptive", artifact=art)
    assert ctrl.period == spec.simulation.dt and ctrl.inputs == "tau"
    tau = ctrl.step(0.0, ref["q"][0], ref["u"][0])
    np.testing.assert_allclose(tau, ref["tau"][0], rtol=1e-12, atol=1e-9)
    st = ctrl.state
    assert st.step == 1 and st.beta.shape == (5, 1) and st.a_hat.shape == (5, 2)
    with pytest.raises(SpecError, match="^t: the controller is at t = 0.001"):
        ctrl.step(0.5, ref["q"][1], ref["u"][1])
    with pytest.raises(SpecError, match="^u: "):
        ctrl.step(ctrl.period, ref["q"][1])
    with pytest.raises(SpecError, match=r"^q: expected an array of shape \(5, 3\)"):
        ctrl.step(ctrl.period, ref["q"][1][:2], ref["u"][1])
    bad = ref["q"][1].copy()
    bad[0, 0] = np.nan
    with pytest.raises(SimulationError, match="q holds non-finite"):
        ctrl.step(ctrl.period, bad, ref["u"][1])
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.step(0.0, ref["q"][0], ref["u"][0]), tau)
    with pytest.raises(SpecError, match="^agent: no agent named"):
        ctrl.agent("r9")
    assert ctrl.agent("r3").j == 2


def test_the_vm_backend_gives_the_same_inputs(chained4_spec, build):
    import chainsym
    spec = chainsym.load_spec(chained4_spec.path) if hasattr(chained4_spec, "path") else \
        chained4_spec
    spec = spec.with_simulation(t_final=0.01, record_every=1)
    a, b = (chainsym.controller(spec, artifact=build(spec, backend=be))
            for be in ("compiled", "vm"))
    x = spec.agents.init
    np.testing.assert_allclose(a.step(0.0, x), b.step(0.0, x), rtol=1e-12, atol=1e-12)


def test_the_network_block_acts_on_the_controllers_exchanges(build):
    """loss 0 and noise 0 through the network exchange give the ideal exchange's inputs; a
    delay, loss and noise change them, reproducibly (the seed), and the schedule's graph is
    the one in force at each period."""
    import chainsym
    from conftest import ROOT
    spec = chainsym.load_spec(ROOT / "specs" / "chained4-network.yaml").with_simulation(
        t_final=6.0)
    art = build(spec)
    x = spec.agents.init

    def run(s, periods=40):
        ctrl = chainsym.controller(s, artifact=art)
        return np.array([ctrl.step(k * ctrl.period, x) for k in range(periods)]), ctrl
    lossy, c1 = run(spec)
    again, _ = run(spec)
    np.testing.assert_array_equal(lossy, again)
    clean = spec.with_values({"network.delay": None, "network.loss": 0.0,
                              "network.noise": 0.0})
    ideal = spec.with_values({"network": None})
    a, _ = run(clean)
    b, _ = run(ideal, 40)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    assert np.abs(lossy - b).max() > 1e-6
    # from t = 5 s the first schedule entry is in force: c2 alone hears the leader
    assert c1.links(1, step=int(round(5.0 / c1.period)))[2] == 1.0
    assert c1.links(0, step=int(round(5.0 / c1.period)))[2] == 0.0
    assert c1.links(0, step=0)[2] == 1.0


def test_a_spec_without_dynamics_runs_the_kinematic_law_and_refuses_the_others(paper_spec,
                                                                              build):
    import chainsym
    from conftest import PAPER, kinematic_only
    spec = chainsym.load_spec(kinematic_only(PAPER.read_text()))
    assert not getattr(spec.model, "dynamics_given", True)
    art = build(spec)
    for law in ("adaptive", "robust"):
        with pytest.raises(chainsym.SpecError, match=rf"^law: the {law} law needs the "
                           r"robot's dynamics.*\(fix: use the kinematic law"):
            chainsym.controller(spec, law=law, artifact=art)
        from chainsym.runtime.controller import Controller
        with pytest.raises(chainsym.SpecError, match=r"^law: .*model\.dynamics"):
            Controller(spec, law, art)
    # the kinematic law does not read the dynamics: the same inputs as the full spec's
    ctrl = chainsym.controller(spec, law="kinematic", artifact=art)
    full = chainsym.controller(paper_spec, law="kinematic", artifact=build(paper_spec))
    q = spec.agents.init
    for k in range(3):
        u = ctrl.step(k * ctrl.period, q)
        np.testing.assert_allclose(u, full.step(k * full.period, q), rtol=1e-12, atol=1e-12)
        assert u.shape == (spec.m, 2) and np.abs(u).max() > 1.0
