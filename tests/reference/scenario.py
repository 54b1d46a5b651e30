"""The scenario: every number the reference needs taken from the spec dict (agents in spec
order), the classic RK4 step on a dict of arrays, and delta: auto."""

from __future__ import annotations

import numpy as np

from .expr import cabs, compile_expr
from .group import g1_field, g2_field, result_dtype
from .plant import chained_jacobian, chained_of_q


class Scenario:
    """The parts of a chainsym/1 spec the reference needs, as arrays (agents in spec order)."""

    def __init__(self, spec: dict):
        model = spec["model"]
        team = spec["team"]
        if "agents" not in team:
            raise NotImplementedError("reference supports explicit team.agents lists only")
        agents = team["agents"]
        self.names = [a["name"] for a in agents]
        self.m = len(agents)
        ctrl = spec.get("controller", {}) or {}
        self.ctrl = ctrl
        self.form = "B" if "chained_form" in model else "A"

        if self.form == "A":
            if list(model.get("configuration", [])) != ["X", "Y", "theta"] or \
                    list(model.get("velocities", [])) != ["u1", "u2"]:
                raise NotImplementedError("form A reference covers the wheeled robot only")
            self.n = 3
            self.param_names = list(model["parameters"].keys())
            defaults = {k: float(v) for k, v in model["parameters"].items()}
            self.params = {k: np.array([float((a.get("parameters") or {}).get(k, defaults[k]))
                                        for a in agents]) for k in defaults}
            self.q0 = np.array([a["q0"] for a in agents], dtype=float)
            dist = (model.get("disturbances") or {})
            if set(dist) - {"P"}:
                raise NotImplementedError("wheeled robot reference knows the slip P only")
            env_names = ["t", "X", "Y", "theta"] + self.param_names
            if "P" in dist:
                self._P = compile_expr(dist["P"]["expr"], env_names)
                self._P_bound = compile_expr(dist["P"].get("bound", 0.0), env_names)
            else:
                self._P = compile_expr(0.0, env_names)
                self._P_bound = compile_expr(0.0, env_names)
            dyn = model.get("dynamics", {}) or {}
            self.rho = float(dyn.get("disturbance_bound", 0.0))
            # the slipping robot's reduced dynamics (docs/math.md, section 9): the slip's own
            # force on the wheels' axis, m u1' + m P u2 = (tau1 + tau2)/R; the reference knows
            # this one physical force and nothing else
            force = dyn.get("disturbance_force")
            if force is not None and [str(f).replace(" ", "") for f in force] != ["-m*P*u2",
                                                                                  "0"]:
                raise NotImplementedError("the reference knows the slip force (-m P u2, 0) only")
            self.slip_force = force is not None
            self.inertia = list(model.get("inertia_parameters", ["m", "I"]))
            if self.inertia != ["m", "I"]:
                raise NotImplementedError("wheeled robot reference expects a = (m, I)")
            vel_names = ["u1", "u2"]
            self.leader_state0 = np.array(spec["leader"]["q0"], dtype=float)
        else:
            cf = model["chained_form"]
            self.n = int(cf["n"])
            names = ["t"] + [f"x{i + 1}" for i in range(self.n)]
            self._phi, self._phi_bound = [], []
            unc = cf.get("uncertainty") or {}
            for i in range(self.n):
                entry = unc.get(f"x{i + 1}")
                if entry is None:
                    self._phi.append(None)
                    self._phi_bound.append(None)
                else:
                    self._phi.append(compile_expr(entry["expr"], names))
                    self._phi_bound.append(compile_expr(entry.get("bound", 0.0), names))
            self.x0 = np.array([a["x0"] for a in agents], dtype=float)
            vel_names = ["v1", "v2"]
            self.leader_state0 = np.array(spec["leader"]["x0"], dtype=float)

        lv = spec["leader"]["velocities"]
        self._leader_vel = [compile_expr(lv[k], ["t"]) for k in vel_names]

        r = self.n - 2
        self.beta0 = np.array([a.get("beta0", [0.0] * r) for a in agents], dtype=float)
        eps = []
        for a in agents:
            e = a.get("eps", ctrl.get("eps"))
            if e is None:
                raise ValueError(f"no eps for agent {a['name']}")
            e = np.atleast_1d(np.asarray(e, dtype=float))
            eps.append(np.broadcast_to(e, (r,)) if e.size == 1 else e)
        self.eps = np.array(eps, dtype=float)

        # graph: edge [from, to, w] means a_{to,from} = w; undirected adds a_{from,to} = w
        g = spec["graph"]
        if "edges" not in g:
            raise NotImplementedError("reference supports explicit graph.edges only")
        idx = {nm: i for i, nm in enumerate(self.names)}
        A = np.zeros((self.m, self.m))
        directed = bool(g.get("directed", False))
        for edge in g["edges"]:
            fr, to = idx[edge[0]], idx[edge[1]]
            w = float(edge[2]) if len(edge) > 2 else 1.0
            A[to, fr] = w
            if not directed:
                A[fr, to] = w
        self.A = A
        self.b = np.array([float((g.get("leader") or {}).get(nm, 0.0)) for nm in self.names])
        # e = H z - b x_d with H = diag(row sums of A) - A + diag(b)
        self.H = np.diag(A.sum(axis=1)) - A + np.diag(self.b)

        # formation offsets c_j (docs/math.md, section 10): e uses z_i - c_i
        self.offset = np.array([a.get("offset") or [0.0] * self.n for a in agents],
                               dtype=float)
        # saturation: [lo, hi] per input / velocity (+-inf where none is given)
        self.tau_lo, self.tau_hi = self._limits(model.get("input_limits"),
                                                list(model.get("inputs", ["tau1", "tau2"])))
        self.u_lo, self.u_hi = self._limits(model.get("velocity_limits"),
                                            list(model.get("velocities", ["u1", "u2"])))
        self.boundary_layer = float(ctrl.get("boundary_layer") or 0.0)

        sm = ctrl.get("smoothing") or {}
        self.decay = float(sm.get("decay", 1.0))
        self.floor = float(sm.get("floor", 0.0))

    @staticmethod
    def _limits(spec_limits, names):
        lo, hi = np.full(2, -np.inf), np.full(2, np.inf)
        for name, (a, b) in (spec_limits or {}).items():
            lo[names.index(name)], hi[names.index(name)] = float(a), float(b)
        return lo, hi

    def sgn(self, w):
        """sign(w), or sat(w / phi) with a boundary layer phi > 0."""
        if self.boundary_layer > 0:
            return np.clip(w / self.boundary_layer, -1.0, 1.0)
        return np.sign(w)

    # ---- signals ----------------------------------------------------------------------------
    def leader_velocity(self, t):
        return tuple(float(fn({"t": t})) for fn in self._leader_vel)

    def slip(self, q, t):
        """P per agent (form A)."""
        env = {"t": t, "X": q[:, 0], "Y": q[:, 1], "theta": q[:, 2], **self.params}
        return self._per_agent(self._P(env))

    def slip_bound(self, q, t):
        env = {"t": t, "X": q[:, 0], "Y": q[:, 1], "theta": q[:, 2], **self.params}
        return self._per_agent(self._P_bound(env))

    def _per_agent(self, value):
        """A value from an expression as an (m,) array (constants are broadcast)."""
        value = np.asarray(value)
        return value if value.shape == (self.m,) else value * np.ones(self.m)

    def _xenv(self, x, t):
        env = {"t": t}
        for i in range(self.n):
            env[f"x{i + 1}"] = x[:, i]
        return env

    def phi(self, x, t):
        """Form B uncertainty phi(x, t), (m, n)."""
        out = np.zeros(x.shape, dtype=result_dtype(x, t))
        env = self._xenv(x, t)
        for i, fn in enumerate(self._phi):
            if fn is not None:
                out[:, i] = fn(env)
        return out

    def gamma_raw(self, x, q, t):
        """Known bound on |phi| in chained coordinates, per agent (m, n)."""
        out = np.zeros(x.shape, dtype=result_dtype(x, t))
        if self.form == "A":
            # wheeled robot: phi = (0, 0, -P)
            out[:, 2] = cabs(self.slip_bound(q, t))
        else:
            env = self._xenv(x, t)
            for i, fn in enumerate(self._phi_bound):
                if fn is not None:
                    out[:, i] = fn(env)
        return out

    # ---- leader ---------------------------------------------------------------------------
    def leader_rate(self, s, t):
        """Leader state derivative: form A q_d' (no slip), form B x_d'."""
        w1, w2 = self.leader_velocity(t)
        if self.form == "A":
            th = s[2]
            return np.array([w1 * np.cos(th), w1 * np.sin(th), w2])
        return g1_field(s) * w1 + g2_field(s) * w2

    def leader_chained(self, s):
        return chained_of_q(s) if self.form == "A" else s

    def leader_chained_rate(self, s, t):
        if self.form == "A":
            return chained_jacobian(s) @ self.leader_rate(s, t)
        return self.leader_rate(s, t)


def rk4_step(rate, t, s, dt):
    """Classic RK4 on a dict of arrays."""
    k1 = rate(t, s)
    k2 = rate(t + dt / 2, {k: s[k] + dt / 2 * k1[k] for k in s})
    k3 = rate(t + dt / 2, {k: s[k] + dt / 2 * k2[k] for k in s})
    k4 = rate(t + dt, {k: s[k] + dt * k3[k] for k in s})
    return {k: s[k] + dt / 6 * (k1[k] + 2 * k2[k] + 2 * k3[k] + k4[k]) for k in s}


def auto_delta(sc: Scenario, t_final: float, dt: float) -> np.ndarray:
    """delta_k = max_i |x_dk'(t_i)| on the grid t_i = i dt, i = 0..steps, leader by RK4."""
    steps = int(round(t_final / dt))
    s = {"L": sc.leader_state0.copy()}
    rate = lambda t, st: {"L": sc.leader_rate(st["L"], t)}
    best = np.abs(sc.leader_chained_rate(s["L"], 0.0))
    for i in range(steps):
        s = rk4_step(rate, i * dt, s, dt)
        best = np.maximum(best, np.abs(sc.leader_chained_rate(s["L"], (i + 1) * dt)))
    return best
