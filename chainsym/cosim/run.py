"""The co-simulation run: the Controller on the MuJoCo fleet, chainsym's own plant beside it,
the results folder and the summary's ``cosim`` section (what happened, honestly)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .plant import GRAVITY, MujocoFleet, _param, check_supported, import_mujoco, settings

#: the fleet tracks when its final chained error is below this share of its initial one
TRACKS_RATIO = 0.5


def cosim(spec, law: str | None = None, out: Path | None = None, artifact=None,
          plots: bool = True) -> dict:
    """Run ``spec`` under ``law`` on MuJoCo and write the results folder ``out`` (default
    results/<spec>/<law>-mujoco); returns {"folder", "summary" (the summary.json document),
    "data"}. Raises SpecError, BuildError (MuJoCo missing), OutputError."""
    from ..model.vocabulary import has_dynamics, require_law
    from ..pipeline import build, simulate
    from ..report.plots import plot_context, write_plots
    from ..report.results import check_destination, write_results
    from ..runtime.summary import summarise
    from ..runtime.controller import Controller
    law = require_law(spec.form, spec.controller.law if law is None else law, "--law",
                      has_dynamics(spec.model))
    check_supported(spec, law)
    import_mujoco()
    out = Path(out) if out is not None else Path("results") / spec.name / f"{law}-mujoco"
    check_destination(out)
    artifact = artifact or build(spec)
    import warnings
    with warnings.catch_warnings():        # the reference's advice is not the co-simulation's
        warnings.simplefilter("ignore")
        ref = simulate(spec, law, artifact=artifact,            # chainsym's own plant
                       allow_incomplete=True)
    rd = ref.data
    ctrl = Controller(spec, law, artifact)
    dt, steps, every = ctrl.period, spec.simulation.steps, spec.simulation.record_every
    fleet = MujocoFleet(spec, rd["q"][0], rd["u"][0], dt)
    rec: dict[str, list] = {k: [] for k in ("t", "xd", "xd_dot", "qd", "x", "z", "eta",
                                            "beta", "q", "u", "tau", "a_hat", "slip")}
    t0 = time.perf_counter()
    stop = None
    k = 0
    for k in range(steps + 1):
        t = k * dt
        q, u = fleet.measure()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(u))):
            stop = f"the MuJoCo state is not finite at t = {t:.6g} s"
            break
        xd, xdd = ctrl.leader()
        sd, before = ctrl.state.leader, ctrl.state
        try:
            tau = ctrl.step(t, q, u)
        except Exception as exc:            # a law giving a non-finite torque: report it
            from ..errors import SimulationError
            if not isinstance(exc, SimulationError):
                raise
            stop = str(exc)
            break
        if k % every == 0:
            o = ctrl.outputs
            rec["t"].append(t)
            rec["xd"].append(xd)
            rec["xd_dot"].append(xdd)
            rec["qd"].append(sd)
            for name in ("x", "z", "eta"):
                rec[name].append(o[name])
            rec["beta"].append(before.beta)
            rec["a_hat"].append(before.a_hat if law == "adaptive" else
                                ctrl.C[:, ctrl.L.slot("consts", "a_bar")])
            rec["q"].append(q)
            rec["u"].append(u)
            rec["slip"].append(fleet.slip())
        if k == steps:
            if k % every == 0:
                rec["tau"].append(fleet.torques())
            break
        fleet.apply(tau)
        snap = fleet.snapshot()
        stable = fleet.advance()
        if k % every == 0:
            rec["tau"].append(fleet.torques())       # what the actuators delivered
        if not stable:
            fleet.restore(snap)            # MuJoCo reset the state: show the last sane one
            stop = (f"MuJoCo's state became unstable (huge accelerations) between t = "
                    f"{t:.6g} s and {t + dt:.6g} s")
            break
    wall = time.perf_counter() - t0
    n = min(len(v) for v in rec.values())
    data = {key: np.asarray(v[:n], dtype=float) for key, v in rec.items()}
    complete = stop is None
    summary = summarise(spec, law, data, k, wall, complete, stop, artifact.backend,
                        str(artifact.path), ctrl.delta, ref.summary.stiffness,
                        [], 1, list(artifact.manifest.flags))
    doc = summary.to_dict()
    doc["cosim"] = _report(spec, law, data, rd, ref, fleet, complete, stop)
    doc["warnings"] = list(doc.get("warnings", [])) + doc["cosim"]["assumptions_failed"]

    def draw(folder: Path):
        made = write_plots(data, summary.inertia_parameters, folder, list(spec.agents.names),
                           law, spec.form, plot_context(spec, law)) if plots and n > 1 else []
        frame = fleet.render(folder / "mujoco-frame.png")
        return made + ([frame] if frame is not None else [])
    folder = write_results(out, data, doc, draw, agents=summary.agent_arrays())
    return {"folder": folder, "summary": doc, "data": data}


def _err(spec, data) -> np.ndarray:
    return np.linalg.norm(data["x"] - data["xd"][:, None, :], axis=2)     # N x m


def _report(spec, law, data, rd, ref, fleet, complete, stop) -> dict:
    """summary.json's cosim section."""
    mj = fleet.mj
    st = settings(spec)
    ex, er = _err(spec, data), _err(spec, rd)
    er = er[:max(1, ex.shape[0])]          # chainsym's plant over the same time
    m = spec.m
    mu = st.friction
    slip = data["slip"] if data["slip"].size else np.full((0, m, 3), np.nan)
    lateral = np.nanmax(np.abs(slip[:, :, 0]), axis=0) if slip.shape[0] else np.zeros(m)
    longit = (np.nanmax(np.abs(slip[:, :, 1:]), axis=(0, 2)) if slip.shape[0] and
              np.isfinite(slip[:, :, 1:]).any() else np.full(m, np.nan))
    tau_mj = np.max(np.abs(data["tau"]), axis=(0, 2)) if data["tau"].size else np.zeros(m)
    tau_ref = np.max(np.abs(rd["tau"]), axis=(0, 2))
    # the largest wheel torque the contact can pass on: mu (m g / 2) R per wheel
    traction = np.array([mu * _param(spec, j, "m") * GRAVITY / 2 * _param(spec, j, "R")
                         if {"m", "R"} <= dict(spec.model.parameters).keys() else np.nan
                         for j in range(m)])
    bound = [float(d.bound) for d in spec.model.disturbances] if getattr(
        spec.model, "disturbances", None) else []
    fails = []
    if not complete:
        fails.append(f"cosim: the run stopped early: {stop}")
    over = np.flatnonzero(tau_ref > traction)
    if over.size:
        j = int(over[0])
        fails.append(f"cosim: the law asks up to {tau_ref[j]:.3g} N m per wheel on chainsym's "
                     f"plant ({spec.agents.names[j]}), more than the {traction[j]:.3g} N m the "
                     f"contact can pass on at friction {mu:g}: the wheels slip and the "
                     "controller's no-slip-beyond-the-bound assumption fails")
    if bound and np.isfinite(lateral).any() and float(np.nanmax(lateral)) > max(bound):
        j = int(np.nanargmax(lateral))
        fails.append(f"cosim: measured lateral slip up to {lateral[j]:.3g} m/s "
                     f"({spec.agents.names[j]}), above the bound {max(bound):g} m/s the laws "
                     "assume (model.disturbances)")
    first = float(ex[0].max()) if ex.shape[0] else float("nan")
    last = float(ex[-1].max()) if ex.shape[0] else float("nan")
    tracks = bool(complete and ex.shape[0] > 1 and last < TRACKS_RATIO * first)
    if not tracks:
        fails.append(f"cosim: the fleet does not track the leader on MuJoCo: the largest "
                     f"chained error goes from {first:.3g} to {last:.3g}")
    names = spec.agents.names
    return {
        "engine": f"mujoco {mj.__version__}", "model": fleet.source, "friction": mu,
        "timestep": fleet.timestep, "substeps": fleet.substeps,
        "complete": bool(complete), "tracks": tracks,
        "x_error": {"initial": first, "final": last,
                    "final_reference": float(er[-1].max()),
                    "peak": float(ex.max()) if ex.size else None,
                    "peak_reference": float(er.max())},
        "agents": {names[j]: {
            "final_x_error": float(ex[-1, j]) if ex.shape[0] else None,
            "final_x_error_reference": float(er[-1, j]),
            "peak_torque": float(tau_mj[j]), "peak_torque_reference": float(tau_ref[j]),
            "traction_torque": float(traction[j]),
            "peak_lateral_slip": float(lateral[j]),
            "peak_longitudinal_slip": None if not np.isfinite(longit[j]) else float(longit[j]),
        } for j in range(m)},
        "slip_bound": max(bound) if bound else None,
        "assumptions_failed": fails,
    }
