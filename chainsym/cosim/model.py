"""chainsym's own model of the bundled robot as a co-simulation plant (``--plant model``).

The differential-drive robot of the template, as the paper spec's dynamics describe it:
q' = (u1 cos theta, u1 sin theta, u2) with no slip, m u1' = (tau1 + tau2) / R and
I u2' = L (tau1 - tau2) / R, each robot's own m, I, R, L, the torques clipped to
model.input_limits as the MuJoCo actuators' ctrlrange does. It has MujocoFleet's interface,
so ``chainsym cosim --plant model`` runs the same loop, records and report on a plant whose
physics is the law's own: what differs from ``--plant mujoco`` is then the engine's (contact,
slip, the template's wheels), and what differs from ``simulate`` is the zero-order hold.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import SpecError
from .plant import _param, settings


class ModelFleet:
    """The team on chainsym's model, integrated by RK4 with ``substeps`` steps per period."""

    engine = "chainsym model (no slip)"
    source = "the differential-drive model m u1' = (tau1 + tau2)/R, I u2' = L (tau1 - tau2)/R"

    def __init__(self, spec, q0: np.ndarray, u0: np.ndarray | None, dt: float):
        names = {p for p, _ in spec.model.parameters}
        if not {"m", "I", "R", "L"} <= names:
            raise SpecError("model.parameters", "the model plant needs the parameters m, I, "
                            "R, L (mass, yaw inertia, wheel radius, half axle)",
                            "name them so, or use --plant mujoco with your own MJCF")
        m = spec.m
        self.P = np.array([[_param(spec, j, k) for k in ("m", "I", "R", "L")]
                           for j in range(m)])
        self.substeps = settings(spec).substeps
        self.timestep = dt / self.substeps
        lim = {i: (lo, hi) for i, lo, hi in (spec.model.input_limits or ())}
        self.lo = np.array([lim.get(k, (-np.inf, np.inf))[0] for k in range(2)])
        self.hi = np.array([lim.get(k, (-np.inf, np.inf))[1] for k in range(2)])
        self.place(q0, u0)

    def place(self, q0: np.ndarray, u0: np.ndarray | None) -> None:
        self.q = np.array(q0, dtype=float)
        self.u = np.zeros((len(q0), 2)) if u0 is None else np.array(u0, dtype=float)
        self.tau = np.zeros((len(q0), 2))

    def _rate(self, q, u):
        mass, inertia, R, L = self.P.T
        tau = self.tau
        dq = np.column_stack([u[:, 0] * np.cos(q[:, 2]), u[:, 0] * np.sin(q[:, 2]), u[:, 1]])
        du = np.column_stack([(tau[:, 0] + tau[:, 1]) / (R * mass),
                              L * (tau[:, 0] - tau[:, 1]) / (R * inertia)])
        return dq, du

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        return self.q.copy(), self.u.copy()

    def apply(self, tau: np.ndarray) -> None:
        self.tau = np.clip(np.asarray(tau, dtype=float), self.lo, self.hi)

    def torques(self) -> np.ndarray:
        return self.tau.copy()

    def slip(self) -> np.ndarray:
        return np.zeros((len(self.q), 3))

    def advance(self) -> bool:
        h = self.timestep
        for _ in range(self.substeps):
            q, u = self.q, self.u
            a1, b1 = self._rate(q, u)
            a2, b2 = self._rate(q + h / 2 * a1, u + h / 2 * b1)
            a3, b3 = self._rate(q + h / 2 * a2, u + h / 2 * b2)
            a4, b4 = self._rate(q + h * a3, u + h * b3)
            self.q = q + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            self.u = u + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4)
        return bool(np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.u)))

    def snapshot(self) -> tuple:
        return self.q.copy(), self.u.copy()

    def restore(self, snap: tuple) -> None:
        self.q, self.u = snap[0].copy(), snap[1].copy()

    def render(self, path: Path) -> None:
        return None
