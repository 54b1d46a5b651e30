"""What the spec says about the plotted quantities: ``PlotContext`` and ``plot_context``,
which builds it from a spec (``chainsym.report.plots`` draws with it)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np


@dataclass(frozen=True)
class PlotContext:
    """What the spec says about the plotted quantities (all optional; ``plot_context``
    builds it from a spec): the configuration names and which are the position, the units
    where the spec declares them, the agents' true inertia parameters (m x p, drawn with the
    estimates), input limits ({input index: (lo, hi)}: model.input_limits for tau,
    model.velocity_limits for the kinematic law's u) with the inputs' names, the
    recording step, and the times network.schedule switches the graph (step dt of each
    entry; every time axis marks them with a thin dashed line)."""

    configuration: tuple[str, ...] = ()
    position: tuple[int, int] = (0, 1)
    units: Mapping[str, str] = field(default_factory=dict)
    true_parameters: np.ndarray | None = None
    input_limits: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    record_every: int = 1
    dt: float | None = None
    input_names: tuple[str, ...] = ()
    switch_times: tuple[float, ...] = ()
    #: the agents' formation offsets c_j (m x n), None without any: errors are drawn as
    #: ||x_j - x_d - c_j|| as the summary reports them
    offsets: np.ndarray | None = None
    #: "estimated" (adaptive: a_hat moves) or "nominal" (robust: the constant a_bar)
    parameters_kind: str = "estimated"
    #: the paths drawn from every step: (t, q (N x m x 2), qd (N x 2)) of the position, from
    #: a second run recording every step (``dense_path``); None: the recorded samples
    dense_path: tuple | None = None
    #: model.position / model.heading as declared (configuration indices), None when not:
    #: errors.png then adds the physical errors in m and rad
    declared_position: tuple[int, int] | None = None
    declared_heading: int | None = None


def plot_context(spec, law: str) -> PlotContext:
    """The PlotContext of ``spec``: the model's ``position`` (when declared, else the first
    two configuration variables), its ``units`` and ``input_limits`` when the spec has
    them, the agents' true inertia parameters and the schedule's switch times."""
    model = spec.model
    sim = spec.simulation
    config = model.state_names
    pos = getattr(model, "position", None)
    position = tuple(config.index(p) if isinstance(p, str) else int(p) for p in pos) \
        if pos else (0, 1)
    units = dict(getattr(model, "units", None) or {})
    if pos and len(config) > max(position):        # model.position is drawn in metres
        for i in position:
            units.setdefault(config[i], "m")
    true = None
    inertia = tuple(getattr(model, "inertia_parameters", ()) or ())
    if inertia:
        names = list(model.parameter_names)
        cols = [names.index(a) for a in inertia]
        true = np.array(spec.agents.parameters[:, cols], dtype=float)
    # the kinematic law's plotted inputs are the velocities u (velocity_limits), the
    # dynamic laws' the actuator inputs tau (input_limits)
    kinematic = law == "kinematic"
    which = "velocity_limits" if kinematic else "input_limits"
    inputs = list(getattr(model, "velocities" if kinematic else "inputs", ()) or ())
    limits = {}
    raw = getattr(model, which, None)
    if raw:
        items = raw.items() if isinstance(raw, Mapping) else raw
        for item in items:
            if len(item) == 3:                      # (index, lo, hi), as the loader stores
                i, lo, hi = item
                limits[int(i)] = (float(lo), float(hi))
            elif item[0] in inputs:                 # (name, (lo, hi))
                limits[inputs.index(item[0])] = (float(item[1][0]), float(item[1][1]))
    heading = getattr(model, "heading", None)
    if heading is not None and len(config) > heading:      # model.heading is in radians
        units.setdefault(config[heading], "rad")
    net = getattr(spec, "network", None)
    switches = tuple(s.step * sim.dt for s in net.schedule) if net is not None else ()
    offsets = np.array(spec.agents.offsets(spec.n), dtype=float) if spec.has_offsets else None
    return PlotContext(config, position, units, true, limits, sim.record_every, sim.dt,
                       tuple(inputs), switches, offsets,
                       "nominal" if law == "robust" else "estimated", None,
                       tuple(position) if pos else None, heading)


#: most agent-steps a second run records densely for paths.png (it records every array,
#: about 20 numbers per agent-step, before the positions alone are kept: ~80 MB at most)
DENSE_PATH_LIMIT = 500_000


def dense_path(spec, law: str, artifact, result_data) -> tuple | None:
    """(t, q, qd) of the planar position at every step, for paths.png, from a second run
    of the same spec with record_every 1 (the integration does not depend on what is
    recorded: the same trajectory, every step of it); None when the record is already dense,
    the model has no position, the run did not complete, or it would record more than
    DENSE_PATH_LIMIT agent-steps."""
    from ..runtime.simulate import simulate
    model, sim = spec.model, spec.simulation
    if not model.is_form_a or model.position is None or sim.record_every <= 1:
        return None
    t = np.asarray(result_data["t"])
    if not t.size or abs(float(t[-1]) - sim.t_final) > 1e-9 * max(sim.t_final, 1.0) or \
            spec.m * (sim.steps + 1) > DENSE_PATH_LIMIT:
        return None
    res = simulate(spec.with_simulation(record_every=1), law, artifact=artifact, threads=1,
                   quiet=True)
    if not res.stop.complete:
        return None
    ix, iy = model.position
    q, qd = res.data["q"], res.data["qd"]
    return (np.asarray(res.data["t"]), np.stack([q[:, :, ix], q[:, :, iy]], axis=-1),
            np.stack([qd[:, ix], qd[:, iy]], axis=-1))
