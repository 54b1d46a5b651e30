"""The summary of one run: a typed record, and the summary.json it writes.

``Summary`` and ``AgentSummary`` are what the CLI prints, the plots label and the API
returns; ``Summary.to_dict()`` is the content of summary.json (docs/spec.md lists its keys)
and ``Summary.agent_arrays()`` that of agents.npz for a team of more than LARGE_TEAM agents.
``summarise`` makes one from the recorded data, with array operations only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.spec import Spec
from ..model.team import LARGE_TEAM
from .preflight import Stiffness
from .agents import FIGURES, AgentSummary, AgentTable  # noqa: F401  (AgentSummary: re-exported)

#: the per-agent figures of a large team, beside summary.json
AGENTS_FILE = "agents.npz"


@dataclass(frozen=True)
class Summary:
    """One run: what ran, how far it got, the errors reached and the checks' figures.

    ``Result.summary`` is one; ``to_dict()`` gives summary.json (docs/spec.md lists its
    keys), ``to_dataframe()`` the per-agent figures as a table, ``agents`` the same as a
    sequence of ``AgentSummary`` records (``summary.agents[0].final_z_error``).

    Attributes
    ----------
    max_final_z_error, max_final_x_error : float or None
        The largest final ||z_j - x_d - c_j|| and ||x_j - x_d - c_j|| over the agents.
    complete : bool
        Whether the run reached t_final; ``reason`` says why not.
    t_reached, dt, t_final : float
        Times in s.
    """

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
    agents: AgentTable                  # per agent (AgentSummary objects on demand)
    stiffness: Stiffness                # the estimate (summary.json: dt_rate, rate, ok)
    warnings: tuple[str, ...]
    threads: int
    flags: tuple[str, ...]              # compiler flags of the artifact
    inertia_parameters: tuple[str, ...]  # form A: the names of a (estimated by adaptive)
    #: with model.position: the smallest distance between two robots over the samples (m),
    #: the pair's names and the time
    min_distance: float | None = None
    min_distance_pair: tuple[str, str] | None = None
    min_distance_t: float | None = None
    has_position: bool = False
    max_beta_step: float | None = None  # max over recorded samples of |beta'| dt (rad per step)
    #: what the run was made with and what ``chainsym animate`` reads (added keys; results
    #: written before them lack them): see ``run_context``
    context: dict | None = None
    #: with a network block: its settings (runtime.network.settings) and, with a schedule,
    #: ``after_last_switch`` (see ``network_summary``); None without one
    network: dict | None = None
    #: messages lost and sent over the steps simulated (counted by the engine; None when it
    #: did not count them)
    messages_lost: int | None = None
    messages: int | None = None
    #: the closed loop's checks (runtime/closedloop.py): summary.json's stiffness.closed_loop
    #: (peak dt * rho, its mode, agent and t) and ``transient`` (per agent at t = 0)
    closed_loop: dict | None = None
    #: --check-dt: the step-error estimate (runtime/dtcheck.py), summary.json's dt_check
    dt_check: dict | None = None

    @property
    def lost_fraction(self) -> float | None:
        """messages_lost / messages, None when not counted (or no message was sent)."""
        if self.messages_lost is None or not self.messages:
            return None
        return self.messages_lost / self.messages

    #: a large team's per-agent spec values for agents.npz (eps, parameters, graph links)
    context_arrays: dict | None = None

    @property
    def large(self) -> bool:
        """More than LARGE_TEAM agents: statistics in summary.json, agents.npz beside it."""
        return self.m > LARGE_TEAM

    def agent_arrays(self) -> dict[str, np.ndarray] | None:
        """The content of agents.npz (None for a team of at most LARGE_TEAM agents)."""
        if not self.large:
            return None
        return {**self.agents.arrays(), **(self.context_arrays or {})}

    def to_dataframe(self):
        """The per-agent figures as a pandas DataFrame, one row per agent.

        Returns
        -------
        pandas.DataFrame
            Indexed by agent name (index ``agent``, the spec's order); columns as in
            summary.json's ``agents``: ``final_x_error``, ``peak_x_error``,
            ``final_z_error``, ``peak_z_error`` (norms of x - x_d - c and z - x_d - c),
            ``peak_input``; with ``model.position`` / ``model.heading`` the physical
            errors ``final_position_error`` (m), ``final_heading_error`` (rad), ...; with
            limits ``saturated_fraction.<input>`` and ``peak_demand.<input>``.

        Raises
        ------
        OutputError
            When pandas is not installed (``pip install 'chainsym[pandas]'``).

        Examples
        --------
        >>> result.summary.to_dataframe()["final_z_error"].max()    # doctest: +SKIP
        0.0123
        """
        from .frames import summary_frame
        return summary_frame(self)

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
            **({"agent_statistics": self.agents.statistics(), "agents_file": AGENTS_FILE}
               if self.large else {"agents": self.agents.entries()}),
            "stiffness": {**self.stiffness.to_dict(),
                          **({"closed_loop": self.closed_loop.get("closed_loop")}
                             if self.closed_loop is not None else {})},
            **({"transient": self.closed_loop["transient"]}
               if self.closed_loop is not None and "transient" in self.closed_loop else {}),
            **({"dt_check": self.dt_check} if self.dt_check is not None else {}),
            "warnings": list(self.warnings),
            "threads": self.threads, "flags": list(self.flags),
            "inertia_parameters": list(self.inertia_parameters),
            "max_beta_step": self.max_beta_step,
            **({"min_distance": self.min_distance,
                "min_distance_pair": (list(self.min_distance_pair)
                                      if self.min_distance_pair else None),
                "min_distance_t": self.min_distance_t} if self.has_position else {}),
            **(self.context or {}),
            **({"network": {**self.network, "messages": self.messages,
                            "messages_lost": self.messages_lost,
                            "lost_fraction": self.lost_fraction}}
               if self.network is not None else {}),
        }


def run_context(spec: Spec, law: str) -> dict:
    """The summary.json keys that describe the run's spec: chainsym's version, the agents'
    names, eps and parameters, the gains and smoothing, the graph by agent names, and the
    configuration names with the position and heading indices ``chainsym animate`` uses
    (the model's ``position``/``heading`` when declared, else the first two configuration
    variables and a variable named theta; form B: x1, x2 and no heading). A large team's
    per-agent values and links are left to agents.npz (``context_arrays``)."""
    from ..version import __version__
    model, ctl, team = spec.model, spec.controller, spec.agents
    large = spec.m > LARGE_TEAM
    names = list(team.names) if not large else None
    config = list(model.state_names)
    if model.is_form_a:
        pos = getattr(model, "position", None)
        head = getattr(model, "heading", None)
        position = [config.index(p) if isinstance(p, str) else int(p) for p in pos] \
            if pos else [0, 1]
        if head is not None:
            heading = config.index(head) if isinstance(head, str) else int(head)
        else:
            heading = config.index("theta") if "theta" in config else None
        params = {} if large else {
            a: dict(zip(model.parameter_names, p))
            for a, p in zip(names, team.parameters.tolist())}
    else:
        position, heading, params = [0, 1], None, {}

    def per_agent(a) -> dict:
        if a is None or not a.shape[1]:
            return {}
        return dict(zip(names, a.tolist()))
    leader = [[team.names[j], w] for j, w in spec.graph.leader]
    graph = ({"directed": spec.graph.directed, "links": len(spec.graph.edges),
              "leader": leader} if large else
             {"directed": spec.graph.directed,
              "edges": [[names[i], names[j], w] for i, j, w in spec.graph.edges],
              "leader": leader})
    gains = {"K": list(ctl.K), "Gamma": list(ctl.Gamma), "gamma_a": ctl.gamma_a}
    if not large:
        gains.update(a_bar=per_agent(team.a_bar), a_hat0=per_agent(team.a_hat0))
    return {
        "chainsym_version": __version__,
        **({} if large else {"agent_names": names, "eps": per_agent(team.eps),
                             "agent_parameters": params}),
        "gains": gains,
        "smoothing": {"decay": ctl.decay, "floor": ctl.floor},
        "graph": graph,
        "configuration": config,
        "position": position,
        "heading": heading,
    }


def context_arrays(spec: Spec) -> dict[str, np.ndarray]:
    """agents.npz's spec values of a large team: eps, parameters, a_bar, a_hat0 and the
    links (edge_from, edge_to as agent indices, edge_weight)."""
    team, edges = spec.agents, spec.graph.edges
    out = {"eps": np.asarray(team.eps, dtype=float),
           "parameters": np.asarray(team.parameters, dtype=float),
           "edge_from": edges.src, "edge_to": edges.dst, "edge_weight": edges.w}
    for key in ("a_bar", "a_hat0"):
        if getattr(team, key) is not None:
            out[key] = np.asarray(getattr(team, key), dtype=float)
    return out


def summarise(spec: Spec, law: str, data: dict, steps_done: int, wall: float,
              complete: bool, reason: str | None, backend: str, artifact: str,
              delta: np.ndarray, stiffness: Stiffness, warnings: list[str], threads: int,
              flags: list[str], max_beta_step: float | None = None,
              messages_lost: int | None = None, messages: int | None = None,
              closed_loop: dict | None = None) -> Summary:
    """The summary of ``data`` (the recorded arrays of a run of ``spec`` under ``law``);
    ``messages_lost`` and ``messages`` are the engine's counts of the network's messages
    over the steps simulated (summary.json's network.lost_fraction; null when None)."""
    target = data["xd"][:, None, :]
    if spec.has_offsets:                 # z_j tracks x_d + c_j (docs/math.md, section 10)
        target = target + offsets(spec)[None]
    ex = np.linalg.norm(data["x"] - target, axis=2)                     # N x m
    ez = np.linalg.norm(data["z"] - target, axis=2)
    inputs = data["tau"] if "tau" in data else data["eta"]
    peak_in = np.max(np.abs(inputs), axis=(0, 2)) if inputs.shape[0] else np.zeros(spec.m)
    some = ex.shape[0] > 0
    warnings = list(warnings)
    if spec.network is not None and spec.network.schedule:
        from .network import network_warnings   # graphs leaving agents out
        warnings += network_warnings(spec)
    sat = _saturation(spec, law, data, ez, warnings)
    phys = _physical(spec, data) if some else {}
    figures = {"final_x_error": ex[-1] if some else None,
               "peak_x_error": ex.max(axis=0) if some else None,
               "final_z_error": ez[-1] if some else None,
               "peak_z_error": ez.max(axis=0) if some else None,
               "peak_input": peak_in}
    figures.update({k: v for k, v in phys.get("agents", {}).items() if v is not None})
    agents = AgentTable(spec.agents.names, figures, *(sat or (None, None)))
    closest = phys.get("closest")
    if closest is not None and spec.safety_distance is not None \
            and closest[0] < spec.safety_distance:
        warnings.append(f"safety: robots {closest[1][0]} and {closest[1][1]} come within "
                        f"{closest[0]:.3g} m of each other at t = {closest[2]:.6g} s, closer "
                        f"than team.safety_distance = {spec.safety_distance:g} m")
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
        if spec.is_form_a else (), max_beta_step=max_beta_step,
        context=run_context(spec, law),
        context_arrays=context_arrays(spec) if spec.m > LARGE_TEAM else None,
        min_distance=None if closest is None else float(closest[0]),
        min_distance_pair=None if closest is None else closest[1],
        min_distance_t=None if closest is None else float(closest[2]),
        has_position=spec.is_form_a and spec.model.position is not None,
        network=network_summary(spec, data["t"], ex, ez),
        messages_lost=None if messages_lost is None else int(messages_lost),
        messages=None if messages is None else int(messages), closed_loop=closed_loop)


def network_summary(spec: Spec, t: np.ndarray, ex: np.ndarray, ez: np.ndarray
                    ) -> dict | None:
    """summary.json's network object without the message counts: the settings and, with a
    schedule, ``after_last_switch``: over the recorded samples from the last switch on (t >=
    its step times dt), the largest over agents of the final, peak and mean ||z_j - x_d -
    c_j|| and ||x_j - x_d - c_j|| (``ex``, ``ez``: N x m), null without such samples."""
    from .network import settings
    out = settings(spec)
    if out is None or not spec.network.schedule:
        return out
    dt = spec.simulation.dt
    t0 = spec.network.schedule[-1].step * dt
    late = np.asarray(t) >= t0 - 1e-9 * dt
    k = int(late.sum())
    after: dict = {"t": t0, "samples": k}
    for sym, e in (("z", ez), ("x", ex)):
        e = e[late]
        some = k > 0 and e.shape[1] > 0
        after[f"final_{sym}_error"] = float(e[-1].max()) if some else None
        after[f"peak_{sym}_error"] = float(e.max()) if some else None
        after[f"mean_{sym}_error"] = float(e.mean(axis=0).max()) if some else None
    out["after_last_switch"] = after
    return out


def offsets(spec: Spec) -> np.ndarray:
    """The agents' formation offsets c_j (m x n, zeros where an agent has none)."""
    return spec.agents.offsets(spec.n)


def wrap_angle(a):
    """a mapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2 * np.pi)


def _saturation(spec: Spec, law: str, data: dict, ez: np.ndarray, warnings: list[str]):
    """Per agent {input: fraction of samples saturated} and {input: peak |command|} for the
    limited inputs of this law (input_limits for the dynamic laws, velocity_limits for the
    kinematic law); adds a warning when an agent's error grows while it is saturated."""
    model = spec.model
    if not model.is_form_a:
        return None
    if law == "kinematic":
        limits, names, cmd = model.velocity_limits, model.velocities, data.get("u_cmd")
    else:
        limits, names, cmd = model.input_limits, model.inputs, data.get("tau_cmd")
    if not limits or cmd is None:
        return None
    N = cmd.shape[0]
    fracs: dict[str, np.ndarray] = {}
    peaks: dict[str, np.ndarray] = {}
    any_sat = np.zeros(cmd.shape[:2], dtype=bool)                      # N x m
    for i, lo, hi in limits:
        out = (cmd[:, :, i] < lo) | (cmd[:, :, i] > hi)
        any_sat |= out
        fracs[names[i]] = out.mean(axis=0) if N else np.zeros(spec.m)
        peaks[names[i]] = np.abs(cmd[:, :, i]).max(axis=0) if N else np.zeros(spec.m)
    if N > 1:
        # the error grows over a saturated stretch: compare ||z - x_d - c|| across
        # consecutive saturated samples
        grows = any_sat[1:] & any_sat[:-1] & (ez[1:] > ez[:-1])
        gain = np.where(grows, ez[1:] - ez[:-1], 0.0).sum(axis=0)
        bad = np.flatnonzero(gain > np.maximum(0.1 * ez[0], 1e-9))
        if bad.size:
            what = "input_limits" if law != "kinematic" else "velocity_limits"
            names_bad = ", ".join(spec.agents.names[int(j)] for j in bad[:5])
            more = f" and {bad.size - 5} more" if bad.size > 5 else ""
            warnings.append(f"saturation: the tracking error of {names_bad}{more} grows while "
                            f"saturated (by up to {float(gain[bad].max()):.3g}; the theorems do "
                            f"not cover saturation): widen model.{what}, or ask for less "
                            f"(smaller gains, larger eps, matched initial velocities)")
    return fracs, peaks


def physical_errors(q: np.ndarray, qd: np.ndarray, position: tuple[int, int] | None,
                    heading: int | None, c: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Per sample and agent (N x m): ``position``, the distance (m) from each robot to its
    place (the leader's position, plus R(theta_d)(c2, c3) for an agent with formation
    offset c, docs/math.md section 10), and ``heading``, |theta_j - theta_d| wrapped to
    [0, pi] (rad); each only when the model declares it. ``c``: offsets (m x n) or None."""
    out: dict[str, np.ndarray] = {}
    heading_d = qd[:, heading] if heading is not None else None
    if position is not None:
        ix, iy = position
        P = np.stack([q[:, :, ix], q[:, :, iy]], axis=-1)                # N x m x 2
        target = np.stack([qd[:, ix], qd[:, iy]], axis=-1)[:, None, :]    # N x 1 x 2
        if c is not None and heading_d is not None:
            # (c2, c3) is the offset in the leader's body frame (docs/math.md, section 10)
            ca_, sa_ = np.cos(heading_d)[:, None], np.sin(heading_d)[:, None]
            a, b = c[None, :, 1], c[None, :, 2]
            target = target + np.stack([ca_ * a - sa_ * b, sa_ * a + ca_ * b], axis=-1)
        out["position"] = np.linalg.norm(P - target, axis=2)
    if heading_d is not None:
        out["heading"] = np.abs(wrap_angle(q[:, :, heading] - heading_d[:, None]))
    return out


def _physical(spec: Spec, data: dict) -> dict:
    """Physical errors per agent and the closest pair of robots (form A with model.position
    and/or model.heading)."""
    model = spec.model
    if not model.is_form_a or "q" not in data or spec.m == 0:
        return {}
    q, qd = data["q"], data["qd"]
    out: dict = {"agents": {}}
    errors = physical_errors(q, qd, model.position, model.heading,
                             offsets(spec) if spec.has_offsets else None)
    if model.position is not None:
        ep = errors["position"]
        ix, iy = model.position
        P = np.stack([q[:, :, ix], q[:, :, iy]], axis=-1)
        out["agents"]["final_position_error"] = ep[-1]
        out["agents"]["peak_position_error"] = ep.max(axis=0)
        out["closest"] = closest_pair(P, data["t"], spec.agents.names)
    if "heading" in errors:
        eh = errors["heading"]
        out["agents"]["final_heading_error"] = eh[-1]
        out["agents"]["peak_heading_error"] = eh.max(axis=0)
    return out


def closest_pair(P: np.ndarray, t: np.ndarray, names):
    """(distance, (name_i, name_j), time) of the two robots closest to each other over the
    samples of P (N x m x 2), or None with fewer than two robots."""
    N, m = P.shape[:2]
    if m < 2 or N == 0:
        return None
    best = (np.inf, (0, 1), 0)
    if m <= 256:
        iu, ju = np.triu_indices(m, 1)
        for k in range(N):
            d = np.hypot(P[k, iu, 0] - P[k, ju, 0], P[k, iu, 1] - P[k, ju, 1])
            p = int(np.argmin(d))
            if d[p] < best[0]:
                best = (float(d[p]), (int(iu[p]), int(ju[p])), k)
    else:
        from scipy.spatial import cKDTree
        for k in range(N):
            dist, idx = cKDTree(P[k]).query(P[k], k=2)
            j = int(np.argmin(dist[:, 1]))
            if dist[j, 1] < best[0]:
                i2 = int(idx[j, 1])
                best = (float(dist[j, 1]), (min(j, i2), max(j, i2)), k)
    i, j = best[1]
    return best[0], (names[i], names[j]), float(t[best[2]])
