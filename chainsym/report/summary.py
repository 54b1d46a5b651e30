"""The summary of one run: a typed record, and the summary.json it writes.

``Summary`` and ``AgentSummary`` are what the CLI prints, the plots label and the API
returns; ``Summary.to_dict()`` is the content of summary.json (docs/spec.md lists its keys).
``summarise`` makes one from the recorded data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.spec import FormA, Spec
from ..runtime.preflight import Stiffness


@dataclass(frozen=True)
class AgentSummary:
    """One agent's error norms over the recorded samples (None without samples) and its
    largest input (|tau| for the dynamic laws, |eta| for the kinematic law)."""

    name: str
    final_x_error: float | None
    peak_x_error: float | None
    final_z_error: float | None
    peak_z_error: float | None
    peak_input: float

    def to_dict(self) -> dict:
        return {"name": self.name, "final_x_error": self.final_x_error,
                "peak_x_error": self.peak_x_error, "final_z_error": self.final_z_error,
                "peak_z_error": self.peak_z_error, "peak_input": self.peak_input}


@dataclass(frozen=True)
class Summary:
    """One run: what ran, how far it got, the errors reached and the checks' figures."""

    spec_name: str
    spec_hash: str
    law: str
    form: str
    n: int
    m: int
    dt: float
    t_final: float
    t_reached: float
    steps: int                          # steps done
    record_every: int
    wall_time_s: float
    complete: bool
    reason: str | None                  # why the run stopped (StopReason.text)
    backend: str
    artifact: str                       # the generated-code folder
    delta: tuple[float, ...]            # the bounds on |x_d'| used
    max_final_x_error: float | None
    max_final_z_error: float | None
    agents: tuple[AgentSummary, ...]
    stiffness: Stiffness                # the estimate (summary.json: dt_rate, rate, ok)
    warnings: tuple[str, ...]
    threads: int
    flags: tuple[str, ...]              # compiler flags of the artifact
    inertia_parameters: tuple[str, ...]  # form A: the names of a (estimated by adaptive)
    max_beta_step: float | None = None  # max over recorded samples of |beta'| dt (rad per step)
    #: what the run was made with and what ``chainsym animate`` reads (added keys; results
    #: written before them lack them): see ``run_context``
    context: dict | None = None

    def to_dict(self) -> dict:
        """The content of summary.json (without ``files``, which write_results adds)."""
        return {
            "spec_name": self.spec_name, "spec_hash": self.spec_hash, "law": self.law,
            "form": self.form, "n": self.n, "m": self.m, "dt": self.dt,
            "t_final": self.t_final, "t_reached": self.t_reached, "steps": self.steps,
            "record_every": self.record_every, "wall_time_s": self.wall_time_s,
            "complete": self.complete, "reason": self.reason, "backend": self.backend,
            "artifact": self.artifact, "delta": list(self.delta),
            "max_final_x_error": self.max_final_x_error,
            "max_final_z_error": self.max_final_z_error,
            "agents": [a.to_dict() for a in self.agents],
            "stiffness": self.stiffness.to_dict(), "warnings": list(self.warnings),
            "threads": self.threads, "flags": list(self.flags),
            "inertia_parameters": list(self.inertia_parameters),
            "max_beta_step": self.max_beta_step,
            **(self.context or {}),
        }


def run_context(spec: Spec, law: str) -> dict:
    """The summary.json keys that describe the run's spec: chainsym's version, the agents'
    names, eps and parameters, the gains and smoothing, the graph by agent names, and the
    configuration names with the position and heading indices ``chainsym animate`` uses
    (the model's ``position``/``heading`` when declared, else the first two configuration
    variables and a variable named theta; form B: x1, x2 and no heading)."""
    from .. import __version__
    model, ctl = spec.model, spec.controller
    names = [a.name for a in spec.agents]
    if isinstance(model, FormA):
        config = list(model.configuration)
        pos = getattr(model, "position", None)
        head = getattr(model, "heading", None)
        position = [config.index(p) if isinstance(p, str) else int(p) for p in pos] \
            if pos else [0, 1]
        if head is not None:
            heading = config.index(head) if isinstance(head, str) else int(head)
        else:
            heading = config.index("theta") if "theta" in config else None
        params = {a.name: dict(zip(model.parameter_names, a.parameters)) for a in spec.agents}
    else:
        config = [f"x{i + 1}" for i in range(spec.n)]
        position, heading, params = [0, 1], None, {}
    return {
        "chainsym_version": __version__,
        "agent_names": names,
        "eps": {a.name: list(a.eps) for a in spec.agents},
        "agent_parameters": params,
        "gains": {"K": list(ctl.K), "Gamma": list(ctl.Gamma), "gamma_a": ctl.gamma_a,
                  "a_bar": {a.name: list(a.a_bar) for a in spec.agents if a.a_bar},
                  "a_hat0": {a.name: list(a.a_hat0) for a in spec.agents if a.a_hat0}},
        "smoothing": {"decay": ctl.decay, "floor": ctl.floor},
        "graph": {"directed": spec.graph.directed,
                  "edges": [[names[i], names[j], w] for i, j, w in spec.graph.edges],
                  "leader": [[names[j], w] for j, w in spec.graph.leader]},
        "configuration": config,
        "position": position,
        "heading": heading,
    }


def summarise(spec: Spec, law: str, data: dict, steps_done: int, wall: float,
              complete: bool, reason: str | None, backend: str, artifact: str,
              delta: np.ndarray, stiffness: Stiffness, warnings: list[str], threads: int,
              flags: list[str], max_beta_step: float | None = None) -> Summary:
    """The summary of ``data`` (the recorded arrays of a run of ``spec`` under ``law``)."""
    ex = np.linalg.norm(data["x"] - data["xd"][:, None, :], axis=2)      # N x m
    ez = np.linalg.norm(data["z"] - data["xd"][:, None, :], axis=2)
    inputs = data["tau"] if "tau" in data else data["eta"]
    peak_in = np.max(np.abs(inputs), axis=(0, 2)) if inputs.shape[0] else np.zeros(spec.m)
    some = ex.shape[0] > 0
    agents = tuple(AgentSummary(
        name=a.name,
        final_x_error=float(ex[-1, j]) if some else None,
        peak_x_error=float(np.max(ex[:, j])) if some else None,
        final_z_error=float(ez[-1, j]) if some else None,
        peak_z_error=float(np.max(ez[:, j])) if some else None,
        peak_input=float(peak_in[j])) for j, a in enumerate(spec.agents))
    sim = spec.simulation
    return Summary(
        spec_name=spec.name, spec_hash=spec.hash, law=law, form=spec.form, n=spec.n,
        m=spec.m, dt=sim.dt, t_final=sim.t_final,
        t_reached=float(data["t"][-1]) if data["t"].size else 0.0,
        steps=steps_done, record_every=sim.record_every, wall_time_s=wall,
        complete=complete, reason=reason, backend=backend, artifact=artifact,
        delta=tuple(float(v) for v in delta),
        max_final_x_error=float(np.max(ex[-1])) if some and spec.m else None,
        max_final_z_error=float(np.max(ez[-1])) if some and spec.m else None,
        agents=agents, stiffness=stiffness, warnings=tuple(warnings),
        threads=int(threads), flags=tuple(flags),
        inertia_parameters=tuple(spec.model.inertia_parameters)
        if isinstance(spec.model, FormA) else (), max_beta_step=max_beta_step,
        context=run_context(spec, law))
