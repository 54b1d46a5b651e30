"""Vectorised NumPy implementation of the same kinematic closed loop (n = 3 wheeled robot),
written as a user would: agents as arrays, closed-form n = 3 formulas, the neighbour sum as
one sparse matrix product. Used for (c) fixed-step RK4 and, through ``rhs_flat``, for (d)
scipy.integrate.solve_ivp. See benchmarks/handc/kinematic.c for the formulas."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sps


class NumpyKinematic:
    def __init__(self, case):
        self.case = case
        m = case.m
        A = sps.csr_matrix((case.w, case.col, case.rowptr), shape=(m, m))
        deg = np.asarray(A.sum(axis=1)).ravel()
        # e = Lb z - b x_d with Lb = diag(deg + b) - A  (rows = receivers)
        self.Lb = (sps.diags(deg + case.b) - A).tocsr()
        self.b = case.b
        self.eps = case.eps
        self.m2_eps2 = -2.0 / case.eps ** 2
        self.g = np.array([case.delta[0], case.delta[1], case.gamma3 + case.delta[2]])
        self.S = case.S0.T.copy()                # 4 x m
        self.sd = case.sd0.copy()

    def leader(self, sd, t):
        c = self.case
        s, co = np.sin(sd[2]), np.cos(sd[2])
        kd = np.array([c.vd * co, c.vd * s, c.w_amp * np.cos(c.w_freq * t)])
        xd = np.array([-sd[2], sd[0] * co + sd[1] * s, -sd[0] * s + sd[1] * co])
        return kd, xd

    def rhs(self, S, sd, t):
        """(4 x m agent state, leader state, t) -> (4 x m, 3) derivatives."""
        c = self.case
        kd, xd = self.leader(sd, t)
        X, Y, th, be = S
        sth, cth, sb, cb = np.sin(th), np.cos(th), np.sin(be), np.cos(be)
        x2 = X * cth + Y * sth
        x3 = Y * cth - X * sth
        f1, f2 = self.eps * sb, self.eps * cb
        Z = np.empty((c.m, 3))
        Z[:, 0] = -th - f1
        Z[:, 1] = x2 - f2
        Z[:, 2] = x3 - 0.5 * self.eps * f1 * cb + f1 * f2 - x2 * f1
        E = self.Lb @ Z - np.outer(self.b, xd)                  # m x 3
        smooth = np.exp(-c.decay * t) + c.floor
        R = -(E + self.g * E / np.sqrt(E * E + smooth))
        r1, r2, r3 = R[:, 0], R[:, 1], R[:, 2]
        y3 = self.m2_eps2 * (r3 - Z[:, 1] * r1 + f1 * r2 - f2 * r1)
        eta1 = r1 - f2 * y3
        eta2 = r2 + f1 * y3
        u1 = x3 * eta1 + eta2
        P = c.p_amp * np.sin(t)
        K = np.empty_like(S)
        K[0] = u1 * cth + P * sth
        K[1] = u1 * sth - P * cth
        K[2] = -eta1
        K[3] = -y3
        return K, kd

    def run(self, step0: int, nsteps: int, dt: float) -> None:
        S, sd = self.S, self.sd
        for it in range(nsteps):
            t = (step0 + it) * dt
            K1, D1 = self.rhs(S, sd, t)
            K2, D2 = self.rhs(S + 0.5 * dt * K1, sd + 0.5 * dt * D1, t + 0.5 * dt)
            K3, D3 = self.rhs(S + 0.5 * dt * K2, sd + 0.5 * dt * D2, t + 0.5 * dt)
            K4, D4 = self.rhs(S + dt * K3, sd + dt * D3, (step0 + it + 1) * dt)
            S = S + dt / 6 * (K1 + 2 * K2 + 2 * K3 + K4)
            sd = sd + dt / 6 * (D1 + 2 * D2 + 2 * D3 + D4)
        self.S, self.sd = S, sd

    def state(self) -> np.ndarray:
        return self.S.T.copy()

    # ---- solve_ivp interface: y = [S (4 x m, row-major), sd] ----------------------------
    def y0(self) -> np.ndarray:
        return np.concatenate([self.case.S0.T.ravel(), self.case.sd0])

    def rhs_flat(self, t, y):
        m = self.case.m
        K, kd = self.rhs(y[:4 * m].reshape(4, m), y[4 * m:], t)
        return np.concatenate([K.ravel(), kd])
