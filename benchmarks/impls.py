"""Uniform wrappers for the timed implementations: reset() to the initial state, run(n) to
advance n steps from step 0, state() as m x 4 (X, Y, theta, beta)."""

from __future__ import annotations

import numpy as np


class EngineImpl:
    """chainsym's CompiledEngine or VMEngine: one run() call advances n steps."""

    def __init__(self, cr):
        self.cr = cr
        self.m = cr.m
        self.S0, self.sd0 = cr.S.copy(), cr.sd.copy()

    def reset(self) -> None:
        self.cr.S[:] = self.S0
        self.cr.sd[:] = self.sd0
        self.cr.xd_max[:] = 0.0

    def run(self, n: int) -> None:
        res = self.cr.run(0, n)
        if res.status != 0:
            raise RuntimeError(f"chainsym engine stopped: {res}")

    def state(self) -> np.ndarray:
        return self.cr.kin_state()


class HandImpl:
    def __init__(self, h):
        self.h = h
        self.m = h.m
        self.S0, self.sd0 = h.S.copy(), h.sd.copy()

    def reset(self) -> None:
        self.h.S[:] = self.S0
        self.h.sd[:] = self.sd0

    def run(self, n: int) -> None:
        if self.h.run(0, n) != 0:
            raise RuntimeError("hand C: non-finite state")

    def state(self) -> np.ndarray:
        return self.h.state()


class NumpyImpl:
    def __init__(self, nk, dt: float):
        self.nk, self.dt = nk, dt
        self.m = nk.case.m

    def reset(self) -> None:
        self.nk.S = self.nk.case.S0.T.copy()
        self.nk.sd = self.nk.case.sd0.copy()

    def run(self, n: int) -> None:
        self.nk.run(0, n, self.dt)
        if not np.all(np.isfinite(self.nk.S)):
            raise RuntimeError("numpy: non-finite state")

    def state(self) -> np.ndarray:
        return self.nk.state()
