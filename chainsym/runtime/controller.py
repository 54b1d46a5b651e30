"""The generated controller outside chainsym's own plant: ``Controller`` (the whole team,
vectorised) and ``Agent`` (one robot's share, for distributed deployment).

One control period of length ``period`` (the spec's dt), at t = k dt, is (docs/math.md,
sections 4-7; "The controller outside chainsym" there):

1. every agent sends z_j = x(q_j) . f(beta_j)^-1 (minus its formation offset);
   e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x_d) from what it hears;
2. dynamic laws: every agent sends z_j' (from its measured q_j, u_j and e_j);
   e_j' = sum_i a_ji (z_j' - z_i') + b_j (z_j' - x_d');
3. the input to hold over [t, t + dt): velocities clip(T(q) eta) (kinematic law of form A),
   the chained inputs v = eta (form B), torques clip(tau) (adaptive, robust);
4. the controller's own states (beta, a_hat) advance by one RK4 step of their equations with
   the measurements and the messages heard held (the agent's own z, z' follow its stage
   beta: e = e(t) + D_j (z_j - z_j(t)), D_j = sum_i a_ji + b_j); the leader's reference
   (x_d, x_d') by one RK4 step of its own equations.

The functions are the artifact's stage functions (the compiled library through
``casadi.external``, or the interpreter's serialised functions), mapped over the team:
Python is entered once per stage call, never per agent. The network block of the spec
(schedule, delay, loss, noise) acts on the exchanges of step 1 and 2 as in ``simulate``,
with one exchange per period (the exchange number st = 0 of step k).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..artifacts.cache import Artifact
from ..codegen import abi
from ..codegen.layout import Layout
from ..errors import SimulationError, SpecError
from ..model.spec import Spec
from .engine import load_functions
from .exchange import NetExchange, net_setup
from .graph import CSRGraph, build_csr
from .initial import constants, globals_vector, initial_state
from .simulate import leader_velocity_bound

_RK4 = ((0.0, 1.0), (0.5, 2.0), (0.5, 2.0), (1.0, 1.0))   # (stage offset, weight)


@dataclass
class ControllerState:
    """What the controller holds between periods (copies; ``Controller.state``)."""

    t: float                 # the time of the next period (s)
    step: int                # its index k (t = k period)
    beta: np.ndarray         # (m, n - 2), rad
    a_hat: np.ndarray        # (m, p) adaptive law; (m, 0) otherwise
    z: np.ndarray            # (m, n): the last z messages sent (nan before the first step)
    z_dot: np.ndarray        # (m, n): the last z' messages (dynamic laws; nan otherwise)
    leader: np.ndarray       # the leader's state (q_d, form A; x_d, form B)


def _f64(a, shape, what: str) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.shape != shape:
        raise SpecError(what, f"expected an array of shape {shape}, got {arr.shape}",
                        f"pass {what} as a ({', '.join(map(str, shape))}) array")
    if not np.all(np.isfinite(arr)):
        raise SimulationError(f"{what} holds non-finite values",
                              f"measure {what} again; the controller's state is unchanged")
    return arr


class _Core:
    """The stage functions of one law over K agents (K = m for the team, 1 for an agent)."""

    def __init__(self, fns: dict, stages: dict, L: Layout, K: int):
        self.L, self.K = L, K
        self.f = {k: (fns[v].map(K) if K > 1 else fns[v])
                  for k, v in stages.items() if k in ("pre", "mid", "post", "out")}
        self.leader = fns["leader"]

    def call(self, name: str, S, E, ED, t, C, G) -> np.ndarray:
        """A stage function on (K, .) arrays; returns (K, out)."""
        K = self.K
        args = abi.stage_args(s=S.T, e=E.T, ed=ED.T, t=np.full((1, K), t), c=C.T, g=G)
        return np.asarray(self.f[name](*args)).reshape(-1, K).T


class Controller:
    """The team's controller under one law (``chainsym.controller``).

    Parameters
    ----------
    spec : Spec
        The validated spec (team, graph, leader, gains, limits, network).
    law : str
        ``kinematic``, ``adaptive`` or ``robust`` (form B: ``kinematic``).
    artifact : Artifact
        The built artifact of ``spec`` (compiled or vm backend).

    Attributes
    ----------
    period : float
        The control period dt (s), the spec's ``simulation.dt``.
    m, n, nq : int
        Agents, chained dimension, configuration size (form B: n).
    inputs : str
        What ``step`` returns: ``"u"`` (velocities, form A kinematic), ``"v"`` (chained
        inputs, form B) or ``"tau"`` (torques, dynamic laws).
    delta : numpy.ndarray
        The bound on |x_d'| per chained channel the laws use (``controller.delta``, or
        ``auto``: its largest value over the spec's run, as in ``simulate``).

    Examples
    --------
    >>> import numpy as np
    >>> ctrl = chainsym.controller("paper-unicycle", law="kinematic")   # doctest: +SKIP
    >>> q = ctrl.spec.agents.init      # (m, nq) the measured poses     # doctest: +SKIP
    >>> u = ctrl.step(0.0, q)      # (m, 2) velocities to hold for ctrl.period  # doctest: +SKIP
    >>> one = ctrl.agent(0)        # agent 0 alone, fed its neighbours' messages  # doctest: +SKIP
    """

    def __init__(self, spec: Spec, law: str, artifact: Artifact):
        from ..model.vocabulary import has_dynamics, require_law
        require_law(spec.form, law, "law", has_dynamics(spec.model))
        self.spec, self.law, self.artifact = spec, law, artifact
        man = artifact.manifest
        self.L = L = man.layout(law)
        self.stages = man.stage_functions(law)
        self.period = float(spec.simulation.dt)
        self.m, self.n, self.nq = spec.m, spec.n, L.nq
        self.dynamic = L.dynamic
        self.inputs = "tau" if L.dynamic else ("u" if L.is_form_a else "v")
        self.graph: CSRGraph = build_csr(spec.graph, spec.m)
        self.C = constants(spec, L)
        glob = globals_vector(spec, L)
        if spec.controller.delta is not None:
            delta = np.array(spec.controller.delta, dtype=float)
        else:
            delta = leader_velocity_bound(artifact, law, L, spec, spec.simulation.steps,
                                          self.period, glob)
        glob[L.slot("globals", "delta")] = delta
        self.delta = delta
        self.glob = glob
        self._fns = load_functions(artifact, ["leader", *self.stages.values()])
        self._core = _Core(self._fns, self.stages, L, self.m) if self.m else None
        self._G = np.tile(glob[:, None], (1, max(self.m, 1)))
        self.net = net_setup(spec, self.graph)
        self._graphs = self.net.graphs if self.net is not None else (self.graph,)
        s0 = initial_state(spec, L)
        self._w0 = np.concatenate([s0[:, L.slot("state", "beta")],
                                   s0[:, L.slot("state", "a_hat")]], axis=1)
        self.reset()

    # ---- the contract -------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0: beta, a_hat at the spec's beta0, a_hat0; the leader at its q0/x0;
        the network exchange's history emptied."""
        self._k = 0
        self._w = self._w0.copy()
        self._sd = np.array(self.spec.leader.init, dtype=float)
        n = self.n
        self._z = np.full((self.m, n), np.nan)
        self._zd = np.full((self.m, n), np.nan)
        self._nx = (NetExchange(self.net, n, self.dynamic)
                    if self.net is not None and self.net.exchanges else None)
        self._gi = -1
        self._o = np.full((self.m, self.L.nout), np.nan)

    @property
    def state(self) -> ControllerState:
        """The controller's state before the next ``step`` (copies)."""
        L = self.L
        nb = L.n - 2
        return ControllerState(self._k * self.period, self._k, self._w[:, :nb].copy(),
                               self._w[:, nb:].copy(), self._z.copy(), self._zd.copy(),
                               self._sd.copy())

    @property
    def outputs(self) -> dict[str, np.ndarray]:
        """The last step's recorded outputs, each (m, size): x (chained coordinates), z, eta
        and (form A) u_cmd, tau, v (... as trajectory.npz records them; nan before the first
        step)."""
        L = self.L
        return {name: self._o[:, L.slot("out", name)].copy() for name in L.names("out")}

    def leader(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The leader's reference (x_d, x_d') at the next period's time."""
        tt = self._k * self.period if t is None else t
        _, xd, xdd = self._fns["leader"](self._sd, tt, self.glob)
        return np.asarray(xd).ravel(), np.asarray(xdd).ravel()

    def step(self, t: float, q, u=None) -> np.ndarray:
        """One control period from the measurements at time ``t``.

        Parameters
        ----------
        t : float
            The time of the measurement (s); must be the controller's next period,
            k ``period`` (``state.t``); ``reset`` starts again at 0.
        q : array_like, shape (m, nq)
            Measured configurations (form A, the spec's units, e.g. m and rad) or chained
            states x (form B, (m, n)).
        u : array_like, shape (m, 2), optional
            Measured velocities (the spec's ``model.velocities``, e.g. m/s and rad/s);
            required by the adaptive and robust laws, ignored by the kinematic law.

        Returns
        -------
        numpy.ndarray, shape (m, 2)
            The inputs to hold over [t, t + period): torques (N m, the spec's
            ``model.inputs``, after ``model.input_limits``) for the dynamic laws; velocities
            (after ``model.velocity_limits``) for the kinematic law of form A; the chained
            inputs (v1, v2) for form B.

        Raises
        ------
        SpecError
            A measurement of the wrong shape, ``u`` missing for a dynamic law, or ``t`` not
            the next period.
        SimulationError
            A non-finite measurement, or a law that gives a non-finite input.
        """
        k = self._k
        expect = k * self.period
        q, u = self._measured(t, q, u, expect)
        self._use_graph(self.net.graph_at(k) if self.net is not None else 0)
        xd, xdd = self.leader(expect)
        if self._nx is not None:
            self._nx.put_leader(k, 0, xd, xdd)
        out = self._period(k, expect, q, u, xd, xdd) if self.m else np.zeros((self.m, 2))
        self._sd = self._leader_step(self._sd, expect)
        self._k = k + 1
        return out

    def _measured(self, t, q, u, expect: float):
        """q, u checked against the contract (the period's time, shapes, finite)."""
        if not abs(float(t) - expect) <= 1e-9 * max(1.0, abs(expect)):
            raise SpecError("t", f"the controller is at t = {expect:.9g} s (period "
                            f"{self._k}), got t = {float(t):.9g} s", "step once per period "
                            "at t = k * ctrl.period, or call ctrl.reset() to start again at "
                            "t = 0")
        q = _f64(q, (self.m, self.L.nq), "q")
        if self.dynamic:
            if u is None:
                raise SpecError("u", f"the {self.law} law needs the measured velocities",
                                "pass u, an (m, 2) array of the robots' velocities")
            u = _f64(u, (self.m, 2), "u")
        return q, u

    def _period(self, k: int, t: float, q, u, xd, xdd) -> np.ndarray:
        """Period k of the team: the exchanges, the input to hold, (beta, a_hat) advanced."""
        m, L = self.m, self.L
        S = self._state(q, u, self._w)
        zero = np.zeros((m, L.n))
        core, C, G = self._core, self.C, self._G
        Z = core.call("pre", S, zero, zero, t, C, G)
        E = self._exchange(k, 0, Z, xd)
        ZD = ED = zero
        if self.dynamic:
            ZD = core.call("mid", S, E, zero, t, C, G)
            ED = self._exchange(k, 1, ZD, xdd)
            self._zd = ZD
        self._z = Z
        o = core.call("out", S, E, ED, t, C, G)
        self._o = o
        out = o[:, L.slot("out", self._out_entry())]
        if not np.all(np.isfinite(out)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(out), axis=1))[0])
            raise SimulationError(f"the {self.law} law gives a non-finite input for "
                                  f"agent {self.spec.agents.names[bad]} at t = "
                                  f"{t:.6g} s", "check the measurements and eps")
        G_ = self._graphs[self._gi]
        D = np.asarray(G_.scipy().sum(axis=1)).ravel() + G_.b
        self._w = self._advance(q, u, self._w, Z, E, ZD, ED, t, D)
        return out

    def agent(self, j: int | str) -> Agent:
        """Agent j's share of the controller (index or name), for distributed deployment:
        the same numbers as ``step`` from its own measurement and its neighbours' messages."""
        names = self.spec.agents.names
        if isinstance(j, str):
            if j not in names:
                raise SpecError("agent", f"no agent named {j!r}",
                                f"give one of {', '.join(names[:5])}")
            j = names.index(j)
        if not (isinstance(j, (int, np.integer)) and 0 <= j < self.m):
            raise SpecError("agent", f"agent index {j!r} is not in 0..{self.m - 1}",
                            "give an index of team.agents or a name")
        return Agent(self, int(j))

    def links(self, j: int, step: int | None = None) -> tuple[list[int], np.ndarray, float]:
        """(neighbours, a_ji, b_j) of agent j in the graph in force at period ``step``
        (default: the next one): whom j hears, in the order its messages are taken."""
        k = self._k if step is None else int(step)
        G = self._graphs[self.net.graph_at(k) if self.net is not None else 0]
        r0, r1 = G.rowptr[j], G.rowptr[j + 1]
        return G.col[r0:r1].tolist(), G.w[r0:r1].copy(), float(G.b[j])

    # ---- the pieces -----------------------------------------------------------------------
    def _out_entry(self) -> str:
        L = self.L
        if L.dynamic:
            return "tau"
        if L.is_form_a:
            return "u" if L.n_u_lim else "u_cmd"
        return "eta"

    def _state(self, q, u, w) -> np.ndarray:
        L = self.L
        S = np.zeros((q.shape[0], L.ns))
        S[:, L.slot("state", "q")] = q
        if L.dynamic:
            S[:, L.slot("state", "u")] = u
        nb = L.n - 2
        S[:, L.slot("state", "beta")] = w[:, :nb]
        S[:, L.slot("state", "a_hat")] = w[:, nb:]
        return S

    def _advance(self, q, u, w, Z, E, ZD, ED, t, D, core=None, C=None, G=None
                 ) -> np.ndarray:
        """One RK4 step of (beta, a_hat) with q, u and what was heard held: at each stage
        the agent's own z (and z') follow its stage beta, e = E + D (z - Z) and
        e' = ED + D (z' - ZD), D = sum_i a_ji + b_j (the neighbours' and the leader's
        messages of t held over the period)."""
        L = self.L
        core = core or self._core
        C = self.C if C is None else C
        G = self._G if G is None else G
        dt = self.period
        Dc = D[:, None]
        zero = np.zeros_like(E)
        acc, k_prev = np.zeros_like(w), None
        for off, wt in _RK4:
            ts = t + off * dt
            if k_prev is None:
                ws, Es, EDs = w, E, ED
                S = self._state(q, u, ws)
            else:
                ws = w + off * dt * k_prev
                S = self._state(q, u, ws)
                Es = E + Dc * (core.call("pre", S, zero, zero, ts, C, G) - Z)
                EDs = (ED + Dc * (core.call("mid", S, Es, zero, ts, C, G) - ZD)
                       if L.dynamic else zero)
            sd = core.call("post" if L.dynamic else "mid", S, Es, EDs, ts, C, G)
            k_prev = np.concatenate([sd[:, L.slot("state", "beta")],
                                     sd[:, L.slot("state", "a_hat")]], axis=1)
            acc += wt * k_prev
        return w + dt / 6.0 * acc

    def _leader_step(self, sd, t) -> np.ndarray:
        f, g, dt = self._fns["leader"], self.glob, self.period

        def rate(y, tt):
            return np.asarray(f(y, tt, g)[0]).ravel()
        k1 = rate(sd, t)
        k2 = rate(sd + 0.5 * dt * k1, t + 0.5 * dt)
        k3 = rate(sd + 0.5 * dt * k2, t + 0.5 * dt)
        k4 = rate(sd + dt * k3, t + dt)
        return sd + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _use_graph(self, g: int) -> None:
        if g != self._gi:
            self._gi = g
            if self._nx is not None:
                self._nx.set_graph(g)

    def _exchange(self, k: int, part: int, Z: np.ndarray, x: np.ndarray) -> np.ndarray:
        """E (m, n) from the messages Z (m, n) and the leader's x (n)."""
        if self._nx is None:
            return self._graphs[self._gi].exchange(Z, x)
        self._nx.put(k, 0, part, Z.T)
        return self._nx.exchange(k, 0, part, Z.T, x, True).T


class Agent:
    """Agent j's share of a ``Controller``: its own beta, a_hat and leader reference, its
    neighbours' messages passed in. A period at t = k period is::

        z = a.message(t, q, u)                        # send z to the agents that hear j
        zd = a.message_dot(t, q, u, z_heard)          # dynamic laws: send z'
        inp = a.step(t, q, u, z_heard, zd_heard)      # hold inp over the period

    ``z_heard`` (deg, n) and ``zd_heard`` are the neighbours' messages in the order of
    ``neighbours`` (the graph in force at t); the leader's x_d, x_d' are the agent's own
    (``leader``), used when ``b`` > 0. The spec's network block (delay, loss, noise) is the
    team form's model of a network; here the network is yours.

    Attributes
    ----------
    j : int
        The agent's index; ``name`` its name.
    neighbours : list of int
        The agents j hears at the current period, in the order the messages are taken.
    weights : numpy.ndarray
        a_ji of those links; ``b`` the leader weight b_j.
    """

    def __init__(self, ctrl: Controller, j: int):
        self.ctrl, self.j = ctrl, j
        self.name = ctrl.spec.agents.names[j]
        self._core = _Core(ctrl._fns, ctrl.stages, ctrl.L, 1)
        self.C = ctrl.C[j:j + 1]
        self._G = ctrl.glob[:, None]
        self.reset()

    def reset(self) -> None:
        c = self.ctrl
        self._k = 0
        self._w = c._w0[self.j:self.j + 1].copy()
        self._sd = np.array(c.spec.leader.init, dtype=float)

    @property
    def neighbours(self) -> list[int]:
        return self.ctrl.links(self.j, self._k)[0]

    @property
    def weights(self) -> np.ndarray:
        return self.ctrl.links(self.j, self._k)[1]

    @property
    def b(self) -> float:
        return self.ctrl.links(self.j, self._k)[2]

    @property
    def beta(self) -> np.ndarray:
        return self._w[0, :self.ctrl.n - 2].copy()

    @property
    def a_hat(self) -> np.ndarray:
        return self._w[0, self.ctrl.n - 2:].copy()

    def leader(self) -> tuple[np.ndarray, np.ndarray]:
        _, xd, xdd = self.ctrl._fns["leader"](self._sd, self._t(), self.ctrl.glob)
        return np.asarray(xd).ravel(), np.asarray(xdd).ravel()

    def _t(self) -> float:
        return self._k * self.ctrl.period

    def _check(self, t, q, u):
        c = self.ctrl
        if not abs(float(t) - self._t()) <= 1e-9 * max(1.0, self._t()):
            raise SpecError("t", f"agent {self.name} is at t = {self._t():.9g} s, got "
                            f"{float(t):.9g} s", "call message, message_dot and step once "
                            "per period at t = k * period")
        q = _f64(q, (c.L.nq,), "q")[None, :]
        if c.dynamic:
            if u is None:
                raise SpecError("u", f"the {c.law} law needs the measured velocities",
                                "pass u, the robot's 2 velocities")
            u = _f64(u, (2,), "u")[None, :]
        return q, u

    def _e(self, mine: np.ndarray, heard, x: np.ndarray) -> np.ndarray:
        a, b = self.weights, self.b
        n = self.ctrl.n
        heard = (np.zeros((0, n)) if a.size == 0 and (heard is None or np.size(heard) == 0)
                 else _f64(heard, (a.size, n), "z_heard"))
        # the team form's sum: z_j (sum a + b) - sum a_ji z_i - b x_d
        return (mine * (a.sum() + b) - a @ heard - b * x)[None, :]

    def message(self, t: float, q, u=None) -> np.ndarray:
        """z_j (n,): the message this agent sends at time t."""
        q, u = self._check(t, q, u)
        n = self.ctrl.n
        zero = np.zeros((1, n))
        S = self.ctrl._state(q, u, self._w)
        return self._core.call("pre", S, zero, zero, self._t(), self.C, self._G)[0]

    def message_dot(self, t: float, q, u, z_heard) -> np.ndarray:
        """z_j' (n,) (dynamic laws): the second message, from the neighbours' z."""
        q, u = self._check(t, q, u)
        n = self.ctrl.n
        zero = np.zeros((1, n))
        S = self.ctrl._state(q, u, self._w)
        z = self._core.call("pre", S, zero, zero, self._t(), self.C, self._G)[0]
        E = self._e(z, z_heard, self.leader()[0])
        return self._core.call("mid", S, E, zero, self._t(), self.C, self._G)[0]

    def step(self, t: float, q, u=None, z_heard=None, zd_heard=None) -> np.ndarray:
        """The input (2,) to hold over [t, t + period) (see ``Controller.step``); beta and
        a_hat advance one period."""
        c = self.ctrl
        q, u = self._check(t, q, u)
        n, tt = c.n, self._t()
        zero = np.zeros((1, n))
        S = c._state(q, u, self._w)
        xd, xdd = self.leader()
        z = self._core.call("pre", S, zero, zero, tt, self.C, self._G)[0]
        E = self._e(z, z_heard, xd)
        zd = ED = zero
        if c.dynamic:
            if zd_heard is None:
                raise SpecError("zd_heard", f"the {c.law} law needs the neighbours' z' "
                                "messages", "pass zd_heard, what message_dot gave them")
            zd = self._core.call("mid", S, E, zero, tt, self.C, self._G)[0]
            ED = self._e(zd, zd_heard, xdd)
        o = self._core.call("out", S, E, ED, tt, self.C, self._G)[0]
        out = o[c.L.slot("out", c._out_entry())]
        D = np.array([self.weights.sum() + self.b])
        self._w = c._advance(q, u, self._w, z[None, :], E, np.reshape(zd, (1, n)), ED, tt, D,
                             self._core, self.C, self._G)
        self._sd = c._leader_step(self._sd, tt)
        self._k += 1
        return out
