"""The wheeled robot of docs/math.md, section 8 (form A): chained coordinates, their Jacobian, the
kinematics with slip, and the velocity transforms u <-> v."""

from __future__ import annotations

import numpy as np

from .group import result_dtype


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
    out = np.empty(q.shape, dtype=result_dtype(q, u, P))
    out[..., 0], out[..., 1], out[..., 2] = u1 * c + P * s, u1 * s - P * c, u2
    return out


def u_from_v(x, v):
    """u = T v with T = [[x3, 1], [-1, 0]] (v1 = -u2, v2 = u1 + x3 u2)."""
    u = np.empty(v.shape, dtype=result_dtype(x, v))
    u[..., 0], u[..., 1] = x[..., 2] * v[..., 0] + v[..., 1], -v[..., 0]
    return u


def v_from_u(x, u):
    """v = S u = (-u2, u1 + x3 u2)."""
    v = np.empty(u.shape, dtype=result_dtype(x, u))
    v[..., 0], v[..., 1] = -u[..., 1], u[..., 0] + x[..., 2] * u[..., 1]
    return v
