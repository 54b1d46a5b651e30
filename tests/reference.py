"""Independent pure-NumPy reference for chainsym's mathematics (tests only).

This module re-derives, from /work/shared/MATH.md alone, everything the test suite compares
chainsym's compiled simulation against. It imports nothing from chainsym, SymPy or CasADi.
It is deliberately plain: clarity over speed, vectorised over agents where that is easy.

Array conventions: a leading axis runs over agents, so a chained state is (m, n), a
transverse-function Jacobian (m, n, n-2), the matrix chi (m, n, n). Indices in code are
0-based; comments quote MATH.md's 1-based names (x1 = x[..., 0]).

Derivatives: df/dbeta is analytic (closed-form dF_k/db_k of each factor, pushed through the
group product as forward-mode tangents, so it stays complex-analytic); eta' for the dynamic
laws is one complex-step evaluation of the kinematic law along (x', beta', e', 1), exact to
rounding (no subtraction), so it can be compared with chainsym's symbolic derivative at 1e-8.

Public entry point: simulate(spec, law, t_final, dt, record_every=1, gamma=None, delta=None).

Conventions chosen where the brief leaves room (tests relying on them should know):
* delta=None and controller.delta "auto": delta_k = max |x_dk'| over the grid of THIS call
  (i = 0..round(t_final/dt)), so it depends on the horizon; a numeric list in
  controller.delta / controller.gamma is used when the caller passes None.
* gamma "auto": |blockdiag(1, e^{-f1 N})| @ gamma_raw per agent at the current state, with
  gamma_raw = (0, 0, |bound of P|) for the wheeled robot and the spec's uncertainty bounds
  (e.g. 0.1|x2|) for form B.
* B~ = (1/R)[[x3 - L, x3 + L], [1, 1]] uses the agent's own R, L (only a = (m, I) is unknown).
* robust law: the recorded "a_hat" is the constant a_bar (agent value, else controller.a_bar,
  else the model's m, I). adaptive: a_hat(0) = agent a_hat0, else controller.a_hat0, else a_bar.
* initial_velocity: rest gives u(0) = 0; matched gives u(0) = T(q0) eta(0).
* tau recorded at a sample is the law at the recorded state and time.
"""
from __future__ import annotations

import ast
import math
import operator
from typing import Callable

import numpy as np

COMPLEX_STEP = 1e-30


# ============================================================================================
# A tiny restricted expression compiler (spec strings -> closures). Never eval/exec.
# ============================================================================================

def cabs(a):
    """|a| that is complex-step compatible: a * sign(Re a) (equals abs for real input)."""
    a = np.asarray(a)
    if np.iscomplexobj(a):
        return np.where(a.real >= 0, a, -a)
    return np.abs(a)


def _csign(a):
    return np.sign(np.real(a))


_FUNCS: dict[str, Callable] = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "tanh": np.tanh, "Abs": cabs, "sign": _csign, "atan2": np.arctan2,
}
_BINOPS = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
           ast.Div: operator.truediv, ast.Pow: operator.pow}
_UNOPS = {ast.USub: operator.neg, ast.UAdd: operator.pos}


def compile_expr(text, names) -> Callable[[dict], object]:
    """Compile a spec expression (string or number) into a function of an environment dict.

    Only numbers, + - * / **, parentheses, the given names, pi and the whitelisted functions
    are accepted; anything else raises ValueError.
    """
    if isinstance(text, bool):
        raise ValueError(f"boolean is not an expression: {text!r}")
    if isinstance(text, (int, float)):
        value = float(text)
        return lambda env: value
    if not isinstance(text, str):
        raise ValueError(f"expression must be a string or number, got {type(text).__name__}")
    allowed = set(names)
    tree = ast.parse(text, mode="eval")

    def build(node):
        if isinstance(node, ast.Expression):
            return build(node.body)
        if isinstance(node, ast.Constant):
            if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
                raise ValueError(f"bad constant {node.value!r} in {text!r}")
            value = float(node.value)
            return lambda env: value
        if isinstance(node, ast.Name):
            if node.id == "pi":
                return lambda env: math.pi
            if node.id not in allowed or node.id.startswith("_"):
                raise ValueError(f"unknown name {node.id!r} in {text!r}")
            key = node.id
            return lambda env: env[key]
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            op, lhs, rhs = _BINOPS[type(node.op)], build(node.left), build(node.right)
            return lambda env: op(lhs(env), rhs(env))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _UNOPS:
            op, arg = _UNOPS[type(node.op)], build(node.operand)
            return lambda env: op(arg(env))
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
                and node.func.id in _FUNCS and not node.keywords):
            fn, args = _FUNCS[node.func.id], [build(a) for a in node.args]
            return lambda env: fn(*[a(env) for a in args])
        raise ValueError(f"unsupported syntax {type(node).__name__} in {text!r}")

    return build(tree)


# ============================================================================================
# The Lie group of MATH.md section 2 (any n >= 3), vectorised over leading axes
# ============================================================================================

def _dtype(*arrays):
    """Common float/complex dtype of the arguments (complex when any is complex)."""
    return np.result_type(*arrays, 1.0)


def group_product(x, y):
    """x.y: (x1 + y1, e^{y1 N} xbar + ybar); (x.y)_i = x_i + y_i + sum_k y1^k/k! x_{i-k}."""
    x, y = np.asarray(x), np.asarray(y)
    out = (x + y).astype(_dtype(x, y), copy=True)
    n = x.shape[-1]
    y1 = y[..., 0]
    for p in range(2, n):                      # p = i - 1 (0-based), i >= 3
        for k in range(1, p):                  # k = 1 .. i-2
            out[..., p] = out[..., p] + y1 ** k / math.factorial(k) * x[..., p - k]
    return out


def product_jvp(x, dx, y, dy):
    """Directional derivative of x.y along (dx, dy) (the product is polynomial)."""
    x, dx, y, dy = map(np.asarray, (x, dx, y, dy))
    out = (dx + dy).astype(_dtype(x, dx, y, dy), copy=True)
    n = x.shape[-1]
    y1, dy1 = y[..., 0], dy[..., 0]
    for p in range(2, n):
        for k in range(1, p):
            out[..., p] = out[..., p] + (
                y1 ** (k - 1) / math.factorial(k - 1) * dy1 * x[..., p - k]
                + y1 ** k / math.factorial(k) * dx[..., p - k])
    return out


def shift_exp_matrix(s, dim):
    """e^{sN} for the dim x dim lower shift N: entries s^{i-j}/(i-j)! for i >= j."""
    s = np.asarray(s)
    E = np.zeros(s.shape + (dim, dim), dtype=_dtype(s))
    for i in range(dim):
        for j in range(i + 1):
            E[..., i, j] = s ** (i - j) / math.factorial(i - j)
    return E


def shift_exp_apply(s, w):
    """e^{sN} w for w of shape (..., dim)."""
    return np.einsum("...ij,...j->...i", shift_exp_matrix(s, w.shape[-1]), w)


def group_inverse(x):
    """x^{-1} = (-x1, -e^{-x1 N} xbar)."""
    x = np.asarray(x)
    out = np.empty_like(x, dtype=_dtype(x))
    out[..., 0] = -x[..., 0]
    out[..., 1:] = -shift_exp_apply(-x[..., 0], x[..., 1:])
    return out


def group_exp(c):
    """exp(c1 X1 + sum_{j>=2} cj Xj): x1 = c1, xj = sum_{k=2}^{j} c1^{j-k} ck/(j-k+1)!."""
    c = np.asarray(c)
    out = np.zeros_like(c, dtype=_dtype(c))
    n = c.shape[-1]
    out[..., 0] = c[..., 0]
    for p in range(1, n):                      # p = j - 1
        for q in range(1, p + 1):              # q = k - 1
            out[..., p] = out[..., p] + c[..., 0] ** (p - q) * c[..., q] / math.factorial(p - q + 1)
    return out


def group_exp_jvp(c, dc):
    """Directional derivative of group_exp at c along dc."""
    c, dc = np.asarray(c), np.asarray(dc)
    out = np.zeros_like(c, dtype=_dtype(c, dc))
    n = c.shape[-1]
    out[..., 0] = dc[..., 0]
    for p in range(1, n):
        for q in range(1, p + 1):
            r = p - q
            term = c[..., 0] ** r * dc[..., q]
            if r > 0:
                term = term + r * c[..., 0] ** (r - 1) * dc[..., 0] * c[..., q]
            out[..., p] = out[..., p] + term / math.factorial(r + 1)
    return out


def dilation(s, x):
    """d_s(x) = (s x1, s x2, s^2 x3, ..., s^{n-1} xn)."""
    x = np.asarray(x)
    powers = np.array([1] + list(range(1, x.shape[-1])), dtype=float)
    return x * s ** powers


def g1_field(x):
    """g1(x) = (1, 0, x2, ..., x_{n-1})."""
    x = np.asarray(x)
    out = np.zeros_like(x, dtype=_dtype(x))
    out[..., 0] = 1.0
    out[..., 2:] = x[..., 1:-1]
    return out


def g2_field(x):
    out = np.zeros_like(np.asarray(x), dtype=_dtype(x))
    out[..., 1] = 1.0
    return out


def right_jacobian_inv(f):
    """dr_{f^{-1}}(x) = blockdiag(1, e^{-f1 N}) (independent of x)."""
    f = np.asarray(f)
    n = f.shape[-1]
    D = np.zeros(f.shape[:-1] + (n, n), dtype=_dtype(f))
    D[..., 0, 0] = 1.0
    D[..., 1:, 1:] = shift_exp_matrix(-f[..., 0], n - 1)
    return D


def Mz_matrix(z, f, D=None):
    """M_z = [[1, 0], [N zbar, e^{-f1 N}]]  (D = dr_{f^{-1}} may be passed in)."""
    if D is None:
        D = right_jacobian_inv(f)
    M = D.astype(_dtype(z, D), copy=True)
    M[..., 2:, 0] = z[..., 1:-1]             # N zbar = (0, z2, ..., z_{n-1}) below the 1
    return M


# ============================================================================================
# Transverse function (MATH.md section 3)
# ============================================================================================

def transverse_factor(b, e, k, n):
    """F = exp(e (sin b X1 + cos b X_{k+2})) (0-based k, so k = 0 is F_1) and dF/db.

    The exp formula of section 2 with only c1 = a = e sin b and c_{k+2} = c = e cos b nonzero:
    F = (a, 0, .., 0, c, a c/2!, a^2 c/3!, ...), c at 0-based index k+1, i.e. for 0-based
    j >= k+1: F_j = a^{j-k-1} c/(j-k)!.  da/db = c, dc/db = -a.
    """
    a, c = e * np.sin(b), e * np.cos(b)
    F = np.zeros(np.shape(b) + (n,), dtype=_dtype(b))
    dF = np.zeros_like(F)
    F[..., 0], dF[..., 0] = a, c
    for j in range(k + 1, n):
        p = j - k - 1                           # power of a
        F[..., j] = a ** p * c / math.factorial(p + 1)
        dterm = a ** p * (-a)
        if p > 0:
            dterm = dterm + p * a ** (p - 1) * c * c
        dF[..., j] = dterm / math.factorial(p + 1)
    return F, dF


def transverse(beta, eps):
    """f(beta) = F_{n-2}(b_{n-2}) . ... . F_1(b_1) and df/dbeta (analytic).

    beta, eps: (..., n-2). Returns f (..., n) and dfdb (..., n, n-2).
    F_k(b) = exp(eps_k (sin b X1 + cos b X_{k+1})).
    """
    beta = np.asarray(beta)
    eps = np.asarray(eps, dtype=float)
    if eps.shape != beta.shape:
        eps = np.broadcast_to(eps, beta.shape)
    r = beta.shape[-1]
    n = r + 2
    factors, tangents = [], []
    for k in range(r):                         # k = 0 <-> F_1
        F, dF = transverse_factor(beta[..., k], eps[..., k], k, n)
        factors.append(F)
        tangents.append(dF)
    if r == 1:
        return factors[0], tangents[0][..., None]
    zero = np.zeros_like(factors[0])
    # accumulate acc = F_{r} . F_{r-1} . ... with one tangent per beta component
    acc = factors[r - 1]
    dacc = [tangents[r - 1] if k == r - 1 else zero for k in range(r)]
    for idx in range(r - 2, -1, -1):
        nxt = factors[idx]
        dacc = [product_jvp(acc, dacc[k], nxt, tangents[idx] if k == idx else zero)
                for k in range(r)]
        acc = group_product(acc, nxt)
    return acc, np.stack(dacc, axis=-1)


def G_matrix(f, dfdb):
    """G = [g1(f), g2(f), df/dbeta_1, ..., df/dbeta_{n-2}]."""
    G = np.zeros(f.shape + (f.shape[-1],), dtype=_dtype(f, dfdb))
    G[..., 0, 0] = 1.0
    G[..., 2:, 0] = f[..., 1:-1]               # g1(f) = (1, 0, f2, ..., f_{n-1})
    G[..., 1, 1] = 1.0                         # g2 = e2
    G[..., :, 2:] = dfdb
    return G


def z_of(x, f):
    """z = x . f^{-1}."""
    return group_product(x, group_inverse(f))


def frame(x, beta, eps):
    """Everything the laws need from (x, beta): f, df/dbeta, D = dr_{f^{-1}}, z, M_z, chi.

    One e^{-f1 N} serves D, M_z and f^{-1} = (-f1, -e^{-f1 N} fbar).
    """
    f, dfdb = transverse(beta, eps)
    D = right_jacobian_inv(f)
    f_inv = np.empty_like(f)
    f_inv[..., 0] = -f[..., 0]
    f_inv[..., 1:] = -np.einsum("...ij,...j->...i", D[..., 1:, 1:], f[..., 1:])
    z = group_product(x, f_inv)
    M = Mz_matrix(z, f, D)
    chi = M @ G_matrix(f, dfdb)
    return {"f": f, "dfdb": dfdb, "D": D, "z": z, "Mz": M, "chi": chi}


def z_rate(x_dot, beta_dot, z, f, dfdb, D=None, M=None):
    """Chain rule for z = x . f(beta)^{-1}: z' = dr_{f^{-1}} x' - M_z (df/dbeta) beta'.

    From x = z . f: dx = dr_f(z) dz + dl_z(f) df, dr_f^{-1} = dr_{f^{-1}}, M_z = dr_{f^{-1}} dl_z(f).
    """
    D = right_jacobian_inv(f) if D is None else D
    M = Mz_matrix(z, f, D) if M is None else M
    return (np.einsum("...ij,...j->...i", D, x_dot)
            - np.einsum("...ij,...jk,...k->...i", M, dfdb, beta_dot))


# ============================================================================================
# The wheeled robot of MATH.md section 8 (form A)
# ============================================================================================

def chained_of_q(q):
    """x1 = -th, x2 = X cos th + Y sin th, x3 = -X sin th + Y cos th."""
    X, Y, th = q[..., 0], q[..., 1], q[..., 2]
    c, s = np.cos(th), np.sin(th)
    x = np.empty_like(q)
    x[..., 0], x[..., 1], x[..., 2] = -th, X * c + Y * s, -X * s + Y * c
    return x


def chained_jacobian(q):
    """J = d(chained)/dq, (..., 3, 3)."""
    X, Y, th = q[..., 0], q[..., 1], q[..., 2]
    c, s = np.cos(th), np.sin(th)
    J = np.zeros(q.shape[:-1] + (3, 3))
    J[..., 0, 2] = -1.0
    J[..., 1, 0], J[..., 1, 1], J[..., 1, 2] = c, s, -X * s + Y * c
    J[..., 2, 0], J[..., 2, 1], J[..., 2, 2] = -s, c, -X * c - Y * s
    return J


def robot_kinematics(q, u, P):
    """q' = (u1 cos th + P sin th, u1 sin th - P cos th, u2)."""
    th = q[..., 2]
    u1, u2 = u[..., 0], u[..., 1]
    c, s = np.cos(th), np.sin(th)
    out = np.empty(q.shape, dtype=_dtype(q, u, P))
    out[..., 0], out[..., 1], out[..., 2] = u1 * c + P * s, u1 * s - P * c, u2
    return out


def u_from_v(x, v):
    """u = T v with T = [[x3, 1], [-1, 0]] (v1 = -u2, v2 = u1 + x3 u2)."""
    u = np.empty(v.shape, dtype=_dtype(x, v))
    u[..., 0], u[..., 1] = x[..., 2] * v[..., 0] + v[..., 1], -v[..., 0]
    return u


def v_from_u(x, u):
    """v = S u = (-u2, u1 + x3 u2)."""
    v = np.empty(u.shape, dtype=_dtype(x, u))
    v[..., 0], v[..., 1] = -u[..., 1], u[..., 0] + x[..., 2] * u[..., 1]
    return v


# ============================================================================================
# Scenario: every number taken from the spec dict
# ============================================================================================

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

        sm = ctrl.get("smoothing") or {}
        self.decay = float(sm.get("decay", 1.0))
        self.floor = float(sm.get("floor", 0.0))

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
        out = np.zeros(x.shape, dtype=_dtype(x, t))
        env = self._xenv(x, t)
        for i, fn in enumerate(self._phi):
            if fn is not None:
                out[:, i] = fn(env)
        return out

    def gamma_raw(self, x, q, t):
        """Known bound on |phi| in chained coordinates, per agent (m, n)."""
        out = np.zeros(x.shape, dtype=_dtype(x, t))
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


# ============================================================================================
# Theorem 1: the kinematic law
# ============================================================================================

class KinematicLaw:
    """eta(x, beta, e, t) and beta'(x, beta, e, t) for all agents (complex-step safe)."""

    def __init__(self, sc: Scenario, gamma, delta):
        self.sc = sc
        self.gamma = None if gamma is None else np.asarray(gamma, dtype=float)
        self.delta = np.asarray(delta, dtype=float)

    def __call__(self, x, beta, e, t, q=None, fr=None):
        """fr: frame(x, beta, eps) if the caller already has it (for the same x, beta)."""
        sc = self.sc
        if fr is None:
            fr = frame(x, beta, sc.eps)
        D, chi = fr["D"], fr["chi"]
        if self.gamma is None:
            # gamma~ = |blockdiag(1, e^{-f1 N})| @ gamma_raw (bound of phi~ = dr_{f^-1} phi)
            gam = np.einsum("mij,mj->mi", cabs(D), sc.gamma_raw(x, q, t))
        else:
            gam = np.broadcast_to(self.gamma, x.shape)
        Delta = (gam + self.delta) * e / np.sqrt(e ** 2 + np.exp(-sc.decay * t) + sc.floor)
        w = np.linalg.solve(chi, (e + Delta)[..., None])[..., 0]   # w = chi^{-1}(e + Delta)
        # [eta1, eta2, -beta']^T = -w
        return dict(fr, eta=-w[:, :2], beta_dot=w[:, 2:], Delta=Delta)


def resolve_gamma_delta(sc: Scenario, t_final, dt, gamma, delta):
    if gamma is None and isinstance(sc.ctrl.get("gamma", "auto"), (list, tuple)):
        gamma = sc.ctrl["gamma"]
    if delta is None:
        spec_delta = sc.ctrl.get("delta", "auto")
        delta = spec_delta if isinstance(spec_delta, (list, tuple)) else auto_delta(sc, t_final, dt)
    return gamma, np.asarray(delta, dtype=float)


# ============================================================================================
# Closed-loop right-hand sides
# ============================================================================================

def _exchange(sc: Scenario, z, xd):
    """e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x_d)."""
    return sc.H @ z - sc.b[:, None] * xd[None, :]


def kinematic_rhs(sc: Scenario, law: KinematicLaw, t, s, diagnostics=False):
    """Returns (derivatives, diagnostics or None) for the kinematic law (forms A and B)."""
    xd = sc.leader_chained(s["L"])
    if sc.form == "A":
        q = s["q"]
        x = chained_of_q(q)
    else:
        q, x = None, s["x"]
    fr = frame(x, s["beta"], sc.eps)
    e = _exchange(sc, fr["z"], xd)
    out = law(x, s["beta"], e, t, q, fr)
    eta = out["eta"]
    d = {"beta": out["beta_dot"], "L": sc.leader_rate(s["L"], t)}
    if sc.form == "A":
        u = u_from_v(x, eta)
        d["q"] = robot_kinematics(q, u, sc.slip(q, t))
    else:
        d["x"] = g1_field(x) * eta[:, :1] + g2_field(x) * eta[:, 1:2] + sc.phi(x, t)
    if not diagnostics:
        return d, None
    x_dot = (np.einsum("mij,mj->mi", chained_jacobian(q), d["q"]) if sc.form == "A"
             else d["x"])
    return d, dict(out, x=x, x_dot=x_dot, e=e, xd=xd)


def dynamic_rhs(sc: Scenario, law: KinematicLaw, kind: str, t, s, gains):
    """Adaptive (Thm 2) or robust (Thm 3) law on the wheeled robot. Returns (d, tau, diag)."""
    q, u, beta = s["q"], s["u"], s["beta"]
    x = chained_of_q(q)
    q_dot = robot_kinematics(q, u, sc.slip(q, t))                   # true, slip included
    x_dot = np.einsum("mij,mj->mi", chained_jacobian(q), q_dot)
    v = v_from_u(x, u)
    xd = sc.leader_chained(s["L"])
    L_dot = sc.leader_rate(s["L"], t)
    xd_dot = chained_jacobian(s["L"]) @ L_dot

    fr = frame(x, beta, sc.eps)
    e = _exchange(sc, fr["z"], xd)                                  # exchange 1
    out = law(x, beta, e, t, q, fr)
    eta, beta_dot, chi = out["eta"], out["beta_dot"], out["chi"]
    z_dot = z_rate(x_dot, beta_dot, out["z"], out["f"], out["dfdb"], out["D"], out["Mz"])
    e_dot = _exchange(sc, z_dot, xd_dot)                            # exchange 2
    h = COMPLEX_STEP
    pert = law(x + 1j * h * x_dot, beta + 1j * h * beta_dot, e + 1j * h * e_dot, t + 1j * h,
               q + 1j * h * q_dot)
    eta_dot = pert["eta"].imag / h

    vt = v - eta
    Lam = np.einsum("mkj,mk->mj", chi[:, :, :2], e)                 # chi[:, :2]^T e
    x3, x3d = x[:, 2], x_dot[:, 2]
    xi1, xi2 = eta[:, 0], eta[:, 1]
    dxi1, dxi2 = eta_dot[:, 0], eta_dot[:, 1]
    Y = np.zeros((sc.m, 2, 2))
    Y[:, 0, 0] = x3 ** 2 * dxi1 + x3 * dxi2 + x3 * x3d * xi1
    Y[:, 0, 1] = dxi1
    Y[:, 1, 0] = x3 * dxi1 + dxi2 + x3d * xi1
    R, Lh, m_true, I_true = sc.params["R"], sc.params["L"], sc.params["m"], sc.params["I"]
    Bt = np.zeros((sc.m, 2, 2))                                     # B~ = T^T B
    Bt[:, 0, 0], Bt[:, 0, 1] = (x3 - Lh) / R, (x3 + Lh) / R
    Bt[:, 1, 0], Bt[:, 1, 1] = 1.0 / R, 1.0 / R

    K = gains["K"]
    YTv = np.einsum("mki,mk->mi", Y, vt)
    d = {}
    if kind == "adaptive":
        rhs = -K * vt + np.einsum("mij,mj->mi", Y, s["a_hat"]) - Lam
        d["a_hat"] = -gains["Gamma"] * YTv
    else:
        rhs = (-K * vt + np.einsum("mij,mj->mi", Y, gains["a_bar"])
               - gains["gamma_a"] * np.einsum("mij,mj->mi", Y, np.sign(YTv)) - Lam)
        d["a_hat"] = np.zeros_like(s["a_hat"])
    if sc.rho != 0.0:
        rhs = rhs - sc.rho * np.sign(vt)
    tau = np.linalg.solve(Bt, rhs[..., None])[..., 0]
    # plant with the agent's true parameters: m u1' = (tau1 + tau2)/R, I u2' = L (tau1 - tau2)/R
    u_dot = np.stack([(tau[:, 0] + tau[:, 1]) / (R * m_true),
                      Lh * (tau[:, 0] - tau[:, 1]) / (R * I_true)], axis=-1)
    d.update(q=q_dot, u=u_dot, beta=beta_dot, L=L_dot)
    diag = dict(out, x=x, x_dot=x_dot, z_dot=z_dot, e=e, e_dot=e_dot, eta_dot=eta_dot,
                v=v, Y=Y, Lambda=Lam)
    return d, tau, diag


def _agent_vector(sc: Scenario, spec: dict, key: str, default):
    vals = []
    for a in spec["team"]["agents"]:
        vals.append(a.get(key, default))
    return np.array(vals, dtype=float)


# ============================================================================================
# simulate
# ============================================================================================

def simulate(spec: dict, law: str, t_final: float, dt: float, record_every: int = 1,
             gamma=None, delta=None) -> dict[str, np.ndarray]:
    """Fixed-step RK4 of the whole team and the leader; records every record_every steps."""
    sc = Scenario(spec)
    if law not in ("kinematic", "adaptive", "robust"):
        raise ValueError(f"unknown law {law!r}")
    if law != "kinematic" and sc.form != "A":
        raise ValueError("dynamic laws need a form A model")
    gamma, delta = resolve_gamma_delta(sc, t_final, dt, gamma, delta)
    klaw = KinematicLaw(sc, gamma, delta)
    steps = int(round(t_final / dt))

    state = {"beta": sc.beta0.copy(), "L": sc.leader_state0.copy()}
    if sc.form == "A":
        state["q"] = sc.q0.copy()
    else:
        state["x"] = sc.x0.copy()

    dynamic = law != "kinematic"
    if dynamic:
        ctrl = sc.ctrl
        defaults = [float(spec["model"]["parameters"][k]) for k in sc.inertia]
        a_bar_c = ctrl.get("a_bar", defaults)
        a_hat_c = ctrl.get("a_hat0", a_bar_c)
        gains = {"K": np.asarray(ctrl["K"], dtype=float),
                 "Gamma": np.asarray(ctrl.get("Gamma", [0.0, 0.0]), dtype=float),
                 "gamma_a": float(ctrl.get("gamma_a", 0.0)),
                 "a_bar": _agent_vector(sc, spec, "a_bar", a_bar_c)}
        if law == "adaptive":
            state["a_hat"] = _agent_vector(sc, spec, "a_hat0", a_hat_c)
        else:
            state["a_hat"] = gains["a_bar"].copy()    # robust: the constant a_bar is recorded
        state["u"] = np.zeros((sc.m, 2))
        init = (spec.get("simulation") or {}).get("initial_velocity", "rest")
        if init == "matched":
            _, diag = kinematic_rhs(sc, klaw, 0.0, state, diagnostics=True)
            state["u"] = u_from_v(diag["x"], diag["eta"])
        elif init != "rest":
            raise ValueError(f"unknown initial_velocity {init!r}")
        rate = lambda t, s: dynamic_rhs(sc, klaw, law, t, s, gains)[0]
    else:
        rate = lambda t, s: kinematic_rhs(sc, klaw, t, s)[0]

    rec = {k: [] for k in ("t", "x", "xd", "z", "beta")}
    if sc.form == "A":
        rec.update(q=[], qd=[])
    if dynamic:
        rec.update(u=[], tau=[], a_hat=[])

    def record(i, s):
        t = i * dt
        x = chained_of_q(s["q"]) if sc.form == "A" else s["x"]
        f, _ = transverse(s["beta"], sc.eps)
        rec["t"].append(t)
        rec["x"].append(x.copy())
        rec["xd"].append(sc.leader_chained(s["L"]).copy())
        rec["z"].append(z_of(x, f))
        rec["beta"].append(s["beta"].copy())
        if sc.form == "A":
            rec["q"].append(s["q"].copy())
            rec["qd"].append(s["L"].copy())
        if dynamic:
            _, tau, _ = dynamic_rhs(sc, klaw, law, t, s, gains)
            rec["u"].append(s["u"].copy())
            rec["tau"].append(tau)
            rec["a_hat"].append(s["a_hat"].copy())

    for i in range(steps + 1):
        if i % record_every == 0:
            record(i, state)
        if i < steps:
            state = rk4_step(rate, i * dt, state, dt)
    return {k: np.asarray(v) for k, v in rec.items()}
