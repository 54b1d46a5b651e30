"""Theorem 1 (the kinematic law) and the closed-loop right-hand sides: the kinematic law on
forms A and B, and the adaptive (Theorem 2) and robust (Theorem 3) laws on the wheeled
robot."""

from __future__ import annotations

import numpy as np

from .expr import COMPLEX_STEP, cabs
from .group import g1_field, g2_field
from .plant import chained_jacobian, chained_of_q, robot_kinematics, u_from_v, v_from_u
from .scenario import Scenario, auto_delta
from .transverse import frame, z_rate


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


def _exchange(sc: Scenario, z, xd):
    """e_j = sum_i a_ji (z_j - z_i) + b_j (z_j - x_d)."""
    return sc.H @ z - sc.b[:, None] * xd[None, :]


class IdealExchange:
    """Every agent hears its neighbours and the leader at once and exactly (no network
    block); network.NetworkExchange is the other kind."""

    def __init__(self, sc: Scenario):
        self.sc = sc

    def at(self, k: int, s: int) -> None:
        pass

    def first(self, zc, xd):
        return _exchange(self.sc, zc, xd)

    def second(self, z_dot, xd_dot):
        return _exchange(self.sc, z_dot, xd_dot)


def kinematic_rhs(sc: Scenario, law: KinematicLaw, t, s, diagnostics=False, exchange=None):
    """Returns (derivatives, diagnostics or None) for the kinematic law (forms A and B);
    ``exchange`` (default: the ideal one) gives e from the agents' z - c and x_d."""
    exchange = exchange or IdealExchange(sc)
    xd = sc.leader_chained(s["L"])
    if sc.form == "A":
        q = s["q"]
        x = chained_of_q(q)
    else:
        q, x = None, s["x"]
    fr = frame(x, s["beta"], sc.eps)
    e = exchange.first(fr["z"] - sc.offset, xd)          # formation offsets: z_i - c_i
    out = law(x, s["beta"], e, t, q, fr)
    eta = out["eta"]
    d = {"beta": out["beta_dot"], "L": sc.leader_rate(s["L"], t)}
    u = u_cmd = None
    if sc.form == "A":
        u_cmd = u_from_v(x, eta)
        u = np.clip(u_cmd, sc.u_lo, sc.u_hi)              # model.velocity_limits
        d["q"] = robot_kinematics(q, u, sc.slip(q, t))
    else:
        d["x"] = g1_field(x) * eta[:, :1] + g2_field(x) * eta[:, 1:2] + sc.phi(x, t)
    if not diagnostics:
        return d, None
    x_dot = (np.einsum("mij,mj->mi", chained_jacobian(q), d["q"]) if sc.form == "A"
             else d["x"])
    return d, dict(out, x=x, x_dot=x_dot, e=e, xd=xd, u=u, u_cmd=u_cmd)


def dynamic_rhs(sc: Scenario, law: KinematicLaw, kind: str, t, s, gains, exchange=None):
    """Adaptive (Thm 2) or robust (Thm 3) law on the wheeled robot. Returns (d, tau, diag);
    ``exchange`` as for kinematic_rhs, its second() giving e' from z' and x_d'."""
    exchange = exchange or IdealExchange(sc)
    q, u, beta = s["q"], s["u"], s["beta"]
    x = chained_of_q(q)
    q_dot = robot_kinematics(q, u, sc.slip(q, t))                   # true, slip included
    x_dot = np.einsum("mij,mj->mi", chained_jacobian(q), q_dot)
    v = v_from_u(x, u)
    xd = sc.leader_chained(s["L"])
    L_dot = sc.leader_rate(s["L"], t)
    xd_dot = chained_jacobian(s["L"]) @ L_dot

    fr = frame(x, beta, sc.eps)
    e = exchange.first(fr["z"] - sc.offset, xd)                     # exchange 1
    out = law(x, beta, e, t, q, fr)
    eta, beta_dot, chi = out["eta"], out["beta_dot"], out["chi"]
    z_dot = z_rate(x_dot, beta_dot, out["z"], out["f"], out["dfdb"], out["D"], out["Mz"])
    e_dot = exchange.second(z_dot, xd_dot)                          # exchange 2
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
               - gains["gamma_a"] * np.einsum("mij,mj->mi", Y, sc.sgn(YTv)) - Lam)
        d["a_hat"] = np.zeros_like(s["a_hat"])
    if sc.rho != 0.0:
        rhs = rhs - sc.rho * sc.sgn(vt)
    tau_cmd = np.linalg.solve(Bt, rhs[..., None])[..., 0]
    tau = np.clip(tau_cmd, sc.tau_lo, sc.tau_hi)                    # model.input_limits
    # plant with the agent's true parameters: m u1' = (tau1 + tau2)/R, I u2' = L (tau1 - tau2)/R
    # (with the slip force: m u1' + m P u2 = (tau1 + tau2)/R)
    u1_dot = (tau[:, 0] + tau[:, 1]) / (R * m_true)
    if sc.slip_force:
        u1_dot = u1_dot - sc.slip(q, t) * u[:, 1]
    u_dot = np.stack([u1_dot, Lh * (tau[:, 0] - tau[:, 1]) / (R * I_true)], axis=-1)
    d.update(q=q_dot, u=u_dot, beta=beta_dot, L=L_dot)
    diag = dict(out, x=x, x_dot=x_dot, z_dot=z_dot, e=e, e_dot=e_dot, eta_dot=eta_dot,
                v=v, Y=Y, Lambda=Lam, tau_cmd=tau_cmd)
    return d, tau, diag
