"""The co-simulation run: the Controller on the MuJoCo fleet (or on chainsym's own model,
``plant="model"``), chainsym's own plant beside it, the results folder and the summary's
``cosim`` section (what happened, honestly)."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .plant import GRAVITY, MujocoFleet, _param, check_supported, import_mujoco, settings

#: the fleet tracks when its final error z - x_d (what Theorems 1-3 drive to zero; x - x_d
#: is only O(eps)) is below this share of its initial one
TRACKS_RATIO = 0.5
PLANTS = ("mujoco", "model")
_RECORDED = ("t", "xd", "xd_dot", "qd", "x", "z", "eta", "beta", "q", "u", "tau", "a_hat",
             "slip")


def cosim(spec, law: str | None = None, out: Path | None = None, artifact=None,
          plots: bool = True, plant: str = "mujoco") -> dict:
    """Run ``spec`` under ``law`` on ``plant`` (``mujoco``, or ``model``: chainsym's own
    model of the robot through the same loop) and write the results folder ``out`` (default
    results/<spec>/<law>-<plant>); returns {"folder", "summary" (the summary.json document),
    "data"}. Raises SpecError, BuildError (MuJoCo missing), OutputError."""
    from ..runtime.controller import Controller
    law, out, artifact, ref = _prepare(spec, law, out, artifact, plant)
    ctrl = Controller(spec, law, artifact)
    fleet = make_fleet(plant, spec, ref.data["q"][0], ref.data["u"][0], ctrl.period)
    t0 = time.perf_counter()
    data, k, stop = _loop(spec, law, ctrl, fleet)
    return _write(spec, law, out, artifact, ref, ctrl, fleet, plots,
                  (data, k, time.perf_counter() - t0, stop))


def make_fleet(plant: str, spec, q0, u0, dt: float):
    """The plant's fleet (MujocoFleet or ModelFleet) at q0, u0 for control period dt."""
    from ..errors import SpecError
    if plant == "mujoco":
        return MujocoFleet(spec, q0, u0, dt)
    if plant == "model":
        from .model import ModelFleet
        return ModelFleet(spec, q0, u0, dt)
    raise SpecError("--plant", f"'{plant}' is not one of {', '.join(PLANTS)}",
                    "give --plant mujoco or --plant model")


def _prepare(spec, law, out, artifact, plant):
    """The law checked, the destination, the artifact and chainsym's own run (reference)."""
    import warnings
    from ..model.vocabulary import has_dynamics, require_law
    from ..pipeline import build, simulate
    from ..report.results import check_destination
    law = require_law(spec.form, spec.controller.law if law is None else law, "--law",
                      has_dynamics(spec.model))
    check_supported(spec, law)
    if plant == "mujoco":
        import_mujoco()
    out = Path(out) if out is not None else Path("results") / spec.name / f"{law}-{plant}"
    check_destination(out)
    artifact = artifact or build(spec)
    with warnings.catch_warnings():        # the reference's advice is not the co-simulation's
        warnings.simplefilter("ignore")
        ref = simulate(spec, law, artifact=artifact, allow_incomplete=True)
    return law, out, artifact, ref


def _loop(spec, law, ctrl, fleet):
    """The periods: measure, step the controller, hold its torques over one period.
    Returns (the recorded arrays, the last period, why it stopped early or None)."""
    from ..errors import SimulationError
    dt, steps, every = ctrl.period, spec.simulation.steps, spec.simulation.record_every
    rec: dict[str, list] = {key: [] for key in _RECORDED}
    stop, k = None, 0
    for k in range(steps + 1):
        t = k * dt
        q, u = fleet.measure()
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(u))):
            stop = f"the plant's state is not finite at t = {t:.6g} s"
            break
        xd, xdd = ctrl.leader()
        before = ctrl.state
        try:
            tau = ctrl.step(t, q, u)
        except SimulationError as exc:     # a law giving a non-finite torque: report it
            stop = str(exc)
            break
        if k % every == 0:
            _record(rec, ctrl, law, t, (xd, xdd), before, q, u, fleet.slip())
        if k == steps:
            break
        fleet.apply(tau)
        snap = fleet.snapshot()
        stable = fleet.advance()
        if k % every == 0:
            rec["tau"].append(fleet.torques())       # what the actuators delivered
        if not stable:
            fleet.restore(snap)            # MuJoCo reset the state: show the last sane one
            stop = (f"the plant's state became unstable (huge accelerations) between t = "
                    f"{t:.6g} s and {t + dt:.6g} s")
            break
    if k == steps and k % every == 0:
        rec["tau"].append(fleet.torques())
    n = min(len(v) for v in rec.values())
    return {key: np.asarray(v[:n], dtype=float) for key, v in rec.items()}, k, stop


def _record(rec, ctrl, law, t, leader, before, q, u, slip) -> None:
    """One sample: the controller's outputs and states before the step, the measurements."""
    o = ctrl.outputs
    rec["t"].append(t)
    rec["xd"].append(leader[0])
    rec["xd_dot"].append(leader[1])
    rec["qd"].append(before.leader)
    for name in ("x", "z", "eta"):
        rec[name].append(o[name])
    rec["beta"].append(before.beta)
    rec["a_hat"].append(before.a_hat if law == "adaptive" else
                        ctrl.C[:, ctrl.L.slot("consts", "a_bar")])
    rec["q"].append(q)
    rec["u"].append(u)
    rec["slip"].append(slip)


def _write(spec, law, out, artifact, ref, ctrl, fleet, plots, run):
    """summary.json (simulate's, with the cosim section), plots, the frame; the folder."""
    from ..report.plots import plot_context, write_plots
    from ..report.results import write_results
    from ..runtime.summary import summarise
    data, k, wall, stop = run
    complete = stop is None
    summary = summarise(spec, law, data, k, wall, complete, stop, artifact.backend,
                        str(artifact.path), ctrl.delta, ref.summary.stiffness,
                        [], 1, list(artifact.manifest.flags))
    doc = summary.to_dict()
    doc["cosim"] = _report(spec, data, ref.data, fleet, complete, stop)
    doc["warnings"] = list(doc.get("warnings", [])) + doc["cosim"]["assumptions_failed"]
    n = len(data["t"])

    def draw(folder: Path):
        made = write_plots(data, summary.inertia_parameters, folder, list(spec.agents.names),
                           law, spec.form, plot_context(spec, law)) if plots and n > 1 else []
        frame = fleet.render(folder / "mujoco-frame.png") if plots else None
        return made + ([frame] if frame is not None else [])
    folder = write_results(out, data, doc, draw, agents=summary.agent_arrays())
    return {"folder": folder, "summary": doc, "data": data}


def _err(data, key: str = "x") -> np.ndarray:
    return np.linalg.norm(data[key] - data["xd"][:, None, :], axis=2)     # N x m


def _figures(spec, data, rd) -> dict:
    """Per agent: the errors (this run, chainsym's plant over the same time), peak torques,
    the traction torque and the measured slip."""
    m = spec.m
    N = max(1, len(data["t"]))
    slip = data["slip"] if data["slip"].size else np.full((0, m, 3), np.nan)
    names = dict(spec.model.parameters).keys()
    # the largest wheel torque the contact can pass on: mu (m g / 2) R per wheel
    mu = settings(spec).friction
    return {
        "ex": _err(data), "er": _err(rd)[:N], "zx": _err(data, "z"), "zr": _err(rd, "z")[:N],
        "lateral": (np.nanmax(np.abs(slip[:, :, 0]), axis=0) if slip.shape[0]
                    else np.zeros(m)),
        "longit": (np.nanmax(np.abs(slip[:, :, 1:]), axis=(0, 2)) if slip.shape[0] and
                   np.isfinite(slip[:, :, 1:]).any() else np.full(m, np.nan)),
        "tau": (np.max(np.abs(data["tau"]), axis=(0, 2)) if data["tau"].size
                else np.zeros(m)),
        "tau_ref": np.max(np.abs(rd["tau"][:N]), axis=(0, 2)),
        "traction": np.array([mu * _param(spec, j, "m") * GRAVITY / 2 * _param(spec, j, "R")
                              if {"m", "R"} <= names else np.nan for j in range(m)]),
    }


def _failures(spec, f: dict, complete: bool, stop, tracks: bool, engine: str) -> list[str]:
    """The controller's assumptions the run broke, one sentence each."""
    names, mu = spec.agents.names, settings(spec).friction
    bound = [float(d.bound) for d in spec.model.disturbances] if getattr(
        spec.model, "disturbances", None) else []
    fails = []
    if not complete:
        fails.append(f"cosim: the run stopped early: {stop}")
    over = np.flatnonzero(f["tau_ref"] > f["traction"])
    if over.size:
        j = int(over[0])
        fails.append(f"cosim: the law asks up to {f['tau_ref'][j]:.3g} N m per wheel on "
                     f"chainsym's plant ({names[j]}), more than the {f['traction'][j]:.3g} "
                     f"N m the contact can pass on at friction {mu:g}: the wheels slip and "
                     "the controller's no-slip-beyond-the-bound assumption fails")
    lateral = f["lateral"]
    if bound and np.isfinite(lateral).any() and float(np.nanmax(lateral)) > max(bound):
        j = int(np.nanargmax(lateral))
        fails.append(f"cosim: measured lateral slip up to {lateral[j]:.3g} m/s "
                     f"({names[j]}), above the bound {max(bound):g} m/s the laws "
                     "assume (model.disturbances)")
    longit = f["longit"]
    if np.isfinite(longit).any() and float(np.nanmax(longit)) > LONGITUDINAL_SLIP:
        j = int(np.nanargmax(longit))
        fails.append(f"cosim: measured wheel slip up to {longit[j]:.3g} m/s ({names[j]}): "
                     "the wheels spin on the floor, which the laws' model does not have")
    if not tracks:
        zx = f["zx"]
        first, last = (float(zx[0].max()), float(zx[-1].max())) if zx.shape[0] else (
            float("nan"),) * 2
        fails.append(f"cosim: the fleet does not track the leader on {engine}: the largest "
                     f"error z - x_d goes from {first:.3g} to {last:.3g}")
    return fails


#: m/s of a wheel's longitudinal slip R omega - (u1 +- L u2) reported as spinning
LONGITUDINAL_SLIP = 0.5


def _report(spec, data, rd, fleet, complete, stop) -> dict:
    """summary.json's cosim section."""
    f = _figures(spec, data, rd)
    ex, er, zx, zr = f["ex"], f["er"], f["zx"], f["zr"]
    engine = getattr(fleet, "engine", None) or f"mujoco {fleet.mj.__version__}"
    tracks = bool(complete and zx.shape[0] > 1 and
                  float(zx[-1].max()) < TRACKS_RATIO * float(zx[0].max()))
    fails = _failures(spec, f, complete, stop, tracks,
                      "MuJoCo" if engine.startswith("mujoco") else "chainsym's model")
    names, bound = spec.agents.names, [float(d.bound) for d in spec.model.disturbances] if \
        getattr(spec.model, "disturbances", None) else []

    def ends(e, r) -> dict:
        ok = e.shape[0] > 0
        return {"initial": float(e[0].max()) if ok else None,
                "final": float(e[-1].max()) if ok else None,
                "final_reference": float(r[-1].max()),
                "peak": float(e.max()) if ok else None, "peak_reference": float(r.max())}
    return {
        "engine": engine, "model": fleet.source, "friction": settings(spec).friction,
        "timestep": fleet.timestep, "substeps": fleet.substeps, "period": spec.simulation.dt,
        "complete": bool(complete), "tracks": tracks,
        "x_error": ends(ex, er), "z_error": ends(zx, zr),
        "agents": {names[j]: {
            "final_x_error": float(ex[-1, j]) if ex.shape[0] else None,
            "final_x_error_reference": float(er[-1, j]),
            "final_z_error": float(zx[-1, j]) if zx.shape[0] else None,
            "final_z_error_reference": float(zr[-1, j]),
            "peak_torque": float(f["tau"][j]), "peak_torque_reference": float(f["tau_ref"][j]),
            "traction_torque": float(f["traction"][j]),
            "peak_lateral_slip": float(f["lateral"][j]),
            "peak_longitudinal_slip": (None if not np.isfinite(f["longit"][j])
                                       else float(f["longit"][j])),
        } for j in range(spec.m)},
        "slip_bound": max(bound) if bound else None,
        "assumptions_failed": fails,
    }
