"""The immutable spec object every later stage reads.

The loader (``chainsym.specfile.load``) builds one ``Spec`` from YAML after validating it; its
expressions are SymPy trees built from a whitelisted parse (``chainsym.specfile.expr``), never
from raw text. ``Spec.canonical`` is a JSON-ready form with sorted keys and ``srepr``
expressions; ``Spec.hash`` is the SHA-256 of that form and keys every cache entry.
"""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Union

import sympy as sp

from .team import LARGE_TEAM, Agent, Edges, Team  # noqa: F401  (Agent: re-exported)


def _optional(default: Any = None) -> Any:
    """A field added after chainsym/1's first fields: left out of the canonical form (and so
    of every hash) while it has its default, so that a spec without it keeps its hashes."""
    return field(default=default, metadata={"omit_default": True, "default": default})

@dataclass(frozen=True)
class Disturbance:
    """A signal entering the kinematics (form A), with a known bound on its magnitude."""

    name: str
    expr: sp.Expr          # as a function of t (and possibly q, parameters)
    bound: sp.Expr         # |signal| <= bound


def _domain_indices(names: tuple[str, ...], domain) -> tuple[tuple[int, float, float, str], ...]:
    return tuple((names.index(v), lo, hi, v) for v, lo, hi in domain)


@dataclass(frozen=True)
class FormA:
    """A physical robot: kinematics q' = h(q, u, d), dynamics, and a map to chained form."""

    parameters: tuple[tuple[str, float], ...]       # (name, default value), spec order
    inertia_parameters: tuple[str, ...]             # the vector a of Property 2
    configuration: tuple[str, ...]                  # q
    velocities: tuple[str, ...]                     # u (length 2)
    inputs: tuple[str, ...]                         # tau (length 2)
    disturbances: tuple[Disturbance, ...]
    kinematics: tuple[sp.Expr, ...]                 # q'_i, in configuration order
    mass_matrix: sp.ImmutableMatrix                 # M(q), 2x2
    input_matrix: sp.ImmutableMatrix                # B(q), 2x2
    coriolis_matrix: sp.ImmutableMatrix             # C(q, u), 2x2
    gravity: sp.ImmutableMatrix                     # G(q), 2x1
    disturbance_bound: sp.Expr                      # rho >= ||D||
    #: x1..xn as functions of q; () when model.chained is left out (the derivation finds it)
    chained_state: tuple[sp.Expr, ...]
    #: v1, v2 as functions of q, u, x; () when left out (derived as x1', x2')
    chained_input: tuple[sp.Expr, ...]
    #: actuator saturation (input index, lo, hi) of the inputs listed in model.input_limits
    input_limits: tuple[tuple[int, float, float], ...] | None = _optional()
    #: saturation of the kinematic law's commanded velocities (velocity index, lo, hi)
    velocity_limits: tuple[tuple[int, float, float], ...] | None = _optional()
    #: configuration indices of the planar position (X, Y) and of the heading
    position: tuple[int, int] | None = _optional()
    heading: int | None = _optional()
    #: model.domain: (configuration name, lo, hi) for the bounded variables, spec order
    domain: tuple[tuple[str, float, float], ...] = field(default=(),
                                                         metadata={"omit_empty": True})
    #: d(q, u, t, disturbances) of M u' + C u + G = B tau + d, simulated in the plant only
    disturbance_force: sp.ImmutableMatrix | None = field(default=None,
                                                         metadata={"omit_empty": True})
    #: False when model.dynamics is left out: M, B stand at the identity, C, G at zero and
    #: only the kinematic law runs (the dynamic laws refuse)
    dynamics_given: bool = _optional(True)

    form = "A"

    @property
    def is_form_a(self) -> bool:
        """True: a physical robot (form B answers False); the one test of the form."""
        return True

    @property
    def n(self) -> int:
        return len(self.chained_state) or len(self.configuration)

    @property
    def state_names(self) -> tuple[str, ...]:
        """The agent's measured state: the configuration q."""
        return self.configuration

    @property
    def nq(self) -> int:
        """The size of the measured state (the configuration)."""
        return len(self.configuration)

    @property
    def domain_indices(self) -> tuple[tuple[int, float, float, str], ...]:
        """model.domain as (state index, lo, hi, variable name), spec order."""
        return _domain_indices(self.state_names, self.domain)

    @property
    def chained_given(self) -> bool:
        """Whether model.chained.state is given (else the derivation searches for it)."""
        return bool(self.chained_state)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p for p, _ in self.parameters)


@dataclass(frozen=True)
class Uncertainty:
    """phi_i of a form-B chained system and its bound gamma_i (both may use x and t)."""

    index: int            # 0-based chained component
    expr: sp.Expr
    bound: sp.Expr


@dataclass(frozen=True)
class FormB:
    """A system already in chained form (Section II): x' = g1 v1 + g2 v2 + phi."""

    n: int
    uncertainty: tuple[Uncertainty, ...]
    parameters: tuple[tuple[str, float], ...] = ()
    #: model.domain: (x name, lo, hi) for the bounded chained states
    domain: tuple[tuple[str, float, float], ...] = field(default=(),
                                                         metadata={"omit_empty": True})

    form = "B"

    @property
    def is_form_a(self) -> bool:
        return False

    @property
    def state_names(self) -> tuple[str, ...]:
        """The agent's state: the chained x1..xn."""
        return tuple(f"x{i}" for i in range(1, self.n + 1))

    @property
    def nq(self) -> int:
        """The size of the state (n)."""
        return self.n

    @property
    def domain_indices(self) -> tuple[tuple[int, float, float, str], ...]:
        """model.domain as (state index, lo, hi, variable name), spec order."""
        return _domain_indices(self.state_names, self.domain)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(p for p, _ in self.parameters)


Model = Union[FormA, FormB]


@dataclass(frozen=True)
class Graph:
    directed: bool
    edges: Edges      # (from, to, weight): a_{to,from} = weight; a tuple of triples is taken
    leader: tuple[tuple[int, float], ...]       # (agent, b_j)

    def __post_init__(self) -> None:
        if not isinstance(self.edges, Edges):
            object.__setattr__(self, "edges", Edges.from_triples(self.edges))


@dataclass(frozen=True)
class Switch:
    """One entry of network.schedule: ``graph`` is in force from the first step that starts
    at or after ``t`` (step index ``step``) until the next entry."""

    t: float
    step: int
    graph: Graph


@dataclass(frozen=True)
class Network:
    """The network block (docs/math.md, "Networks"). ``delay``, ``loss`` and ``noise`` are
    None when not given: a network that gives none of them exchanges as the ideal one (only
    its schedule switches graphs); one that gives any of them, even as 0, goes through the
    network exchange (so that loss: 0, noise: 0 reproduce the ideal run bitwise)."""

    delay: float | None = None        # s, a multiple of dt
    loss: float | None = None         # probability in [0, 1]
    noise: float | None = None        # standard deviation >= 0
    seed: int = 0
    schedule: tuple[Switch, ...] = ()  # sorted by t, every t > 0, steps strictly increasing

    @property
    def exchanges(self) -> bool:
        """Whether the run uses the network exchange (delay, loss or noise given)."""
        return any(v is not None for v in (self.delay, self.loss, self.noise))

    def delay_steps(self, dt: float) -> int:
        return int(round((self.delay or 0.0) / dt))

    def history_steps(self, dt: float, t_final: float) -> int:
        """The delay the engines keep a history for: D, or the run's steps + 1 when D is
        longer (every delivery is then the t = 0 value either way, docs/math.md section
        13), so a delay longer than the run costs no more than the run."""
        return min(self.delay_steps(dt), int(round(t_final / dt)) + 1)


@dataclass(frozen=True)
class Leader:
    init: tuple[float, ...]              # q0 (form A) or x0 (form B)
    velocities: tuple[sp.Expr, ...]      # u (form A, velocities order) or (v1, v2), f(t)


@dataclass(frozen=True)
class Controller:
    law: str                                       # kinematic | adaptive | robust
    gamma: tuple[sp.Expr, ...] | None              # None: auto
    delta: tuple[float, ...] | None                # None: auto
    decay: float
    floor: float
    K: tuple[float, ...]
    Gamma: tuple[float, ...]
    gamma_a: float
    boundary_layer: float = _optional(0.0)         # phi: sat(s/phi) for sign(s) when > 0


@dataclass(frozen=True)
class Simulation:
    t_final: float
    dt: float                                      # the RK4 step (the only method)
    record_every: int
    initial_velocity: str                          # rest | matched

    @property
    def steps(self) -> int:
        return int(round(self.t_final / self.dt))


@dataclass(frozen=True)
class MujocoPlant:
    """plant.mujoco: the MuJoCo co-simulation's settings (chainsym cosim)."""

    friction: float = 0.8            # wheel-ground sliding friction coefficient
    model: str | None = None         # the user's MJCF file (relative to the spec's folder)
    substeps: int = 2                # MuJoCo steps per control period


@dataclass(frozen=True)
class Plant:
    """The plant block: a physics engine for chainsym cosim (None: not given)."""

    mujoco: MujocoPlant | None = None


@dataclass(frozen=True)
class Spec:
    """A validated, immutable chainsym spec: the robot model and the scenario.

    Made by :func:`chainsym.load_spec` (never by hand); every later stage reads it.

    Parameters
    ----------
    format, name, description : str
        The spec's top-level fields (``name`` names the results folder).
    model : FormA or FormB
        The robot (form A: ``configuration``, ``velocities``, ``inputs``, ``parameters``,
        ``position``/``heading`` indices) or a chained system (form B).
    agents : Team
        The team as arrays (``agents.names``, ``agents[j]`` one Agent on demand).
    graph, leader, controller, simulation : records
        The blocks of the same names (``simulation.t_final``, ``simulation.dt`` in s).
    safety_distance : float, optional
        team.safety_distance in m.
    network : Network, optional
        The network block; None for an ideal, fixed network.
    source : str
        The file it was loaded from.
    document : dict
        The plain YAML document, which :meth:`with_values` edits a copy of.

    Attributes
    ----------
    n, m : int
        The chained dimension and the number of agents.
    form : {"A", "B"}
    is_form_a : bool
        Whether the model is a physical robot (form A); every stage asks this, never
        ``form`` or the model's type.
    hash : str
        SHA-256 of the canonical spec (what results and the cache are keyed by).

    Examples
    --------
    >>> import chainsym
    >>> spec = chainsym.load_spec("paper-unicycle")
    >>> spec.form, spec.n, spec.m, spec.agents.names[:2]
    ('A', 3, 5, ('r1', 'r2'))
    >>> spec.with_values({"simulation.t_final": 5}).simulation.t_final
    5.0
    """

    format: str
    name: str
    description: str
    model: Model
    agents: Team          # the team as arrays; a sequence of Agent objects is taken
    graph: Graph
    leader: Leader
    controller: Controller
    simulation: Simulation
    safety_distance: float | None = _optional()      # team.safety_distance (m)
    network: Network | None = _optional()            # None: an ideal, fixed network
    plant: Plant | None = _optional()                # chainsym cosim's engine (plant block)
    source: str = field(default="", compare=False)   # file it came from, for messages
    #: the plain YAML document it was built from (``with_values`` edits a copy of it)
    document: Any = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.agents, Team):
            object.__setattr__(self, "agents", Team.from_agents(self.agents))

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def m(self) -> int:
        return len(self.agents)

    @property
    def form(self) -> str:
        return self.model.form

    @property
    def is_form_a(self) -> bool:
        """Whether the model is a physical robot (form A), else a chained system (form B)."""
        return self.model.is_form_a

    @functools.cached_property
    def has_offsets(self) -> bool:
        """Whether any agent has a formation offset (the exchanged quantity is z - c)."""
        return self.agents.has_offsets

    def canonical(self) -> dict[str, Any]:
        """JSON-ready form with sorted keys; expressions as ``srepr``. A team of more than
        LARGE_TEAM agents holds its generator or its arrays' digests (docs/spec.md)."""
        return _canon(self, self.m > LARGE_TEAM)

    def canonical_json(self) -> str:
        return json.dumps(self.canonical(), sort_keys=True, separators=(",", ":"))

    @functools.cached_property
    def hash(self) -> str:
        """SHA-256 of the canonical form (computed once)."""
        return hashlib.sha256(self.canonical_json().encode()).hexdigest()

    def model_hash(self) -> str:
        """Hash of what the generated code depends on: the model and the controller's
        expressions, but not the law (an artifact holds all three), the team's size, initial
        states or the graph."""
        return self._model_hash

    @functools.cached_property
    def _model_hash(self) -> str:
        payload = {
            "model": _canon(self.model),
            "gamma": _canon(self.controller.gamma),
            "leader_velocities": _canon(self.leader.velocities),
        }
        # what changes the emitted code beyond the model (values stay data): the continuous
        # robust term and the formation offsets in the exchanged z
        if self.controller.boundary_layer > 0:
            payload["boundary_layer"] = True
        if self.has_offsets:
            payload["offsets"] = True
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def with_values(self, values: dict[str, Any]) -> "Spec":
        """A new, validated Spec with the fields at dotted paths changed.

        The same as editing the YAML (docs/spec.md, "Dotted paths"): an agent without its
        own ``eps`` follows a change of ``controller.eps``, one with its own keeps it.

        Parameters
        ----------
        values : dict of str to object
            ``{dotted path: new value}``, e.g. ``{"controller.eps": 0.4,
            "team.agents.r2.q0": [0, 1, 0]}``.

        Returns
        -------
        Spec

        Raises
        ------
        SpecError
            For a path that names nothing, or a changed spec the loader refuses.

        Examples
        --------
        >>> spec.with_values({"controller.eps": 0.4, "simulation.t_final": 5})  # doctest: +SKIP
        """
        from ..specfile.paths import with_values     # the schema validates the result
        return with_values(self, values)

    def with_simulation(self, **changes: Any) -> "Spec":
        """A copy with simulation fields changed, held to the limits of a loaded spec (at
        most MAX_STEPS steps, recorded data within MAX_RECORD_BYTES): SpecError otherwise."""
        from dataclasses import replace

        from .limits import check_run_size
        sim = replace(self.simulation, **changes)
        check_run_size(sim.t_final, sim.dt, sim.record_every, self.model, self.m)
        return replace(self, simulation=sim)


def _canon(obj: Any, large: bool = False) -> Any:
    if isinstance(obj, (Team, Edges)):
        return obj.canonical_form(large)
    if is_dataclass(obj):
        # fields added later are left out while empty (omit_empty) or at their default
        # (omit_default, _optional), so older specs keep their hash
        out = {f.name: _canon(getattr(obj, f.name), large) for f in fields(obj) if f.compare
               and not (f.metadata.get("omit_default")
                        and getattr(obj, f.name) == f.metadata["default"])
               and not (f.metadata.get("omit_empty") and not getattr(obj, f.name))}
        form = getattr(type(obj), "form", None)
        if isinstance(form, str):          # FormA/FormB tag, not Spec.form (a property)
            out["form"] = form
        return out
    if isinstance(obj, sp.MatrixBase):
        return [[sp.srepr(e) for e in obj.row(i)] for i in range(obj.rows)]
    if isinstance(obj, sp.Basic):
        return sp.srepr(obj)
    if isinstance(obj, (list, tuple)):
        return [_canon(o, large) for o in obj]
    if isinstance(obj, float):
        return repr(obj)
    return obj
