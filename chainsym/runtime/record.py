"""The recorded arrays of a run: one sample every record_every steps and one at the last.

``Record`` allocates them (a MemoryError becomes a one-line SimulationError) and copies a
sample from the engine's buffers: the layout's recorded entries (Layout.recorded) of the
outputs, state and constants, the leader's x_d and x_d', and in form A its configuration.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import SimulationError


class Record:
    """The recorded arrays: one sample every record_every steps and one at the last step."""

    def __init__(self, run):
        spec, L = run.spec, run.L
        n, m = spec.n, spec.m
        sim = spec.simulation
        steps = sim.steps
        samples = list(range(0, steps + 1, sim.record_every))
        if samples[-1] != steps:
            samples.append(steps)
        N = len(samples)
        self.form_a = spec.is_form_a
        shapes = {"t": (N,), "xd": (N, n), "xd_dot": (N, n)}
        if self.form_a:
            shapes["qd"] = (N, L.nq)
        self.recorded = [(name, part, L.slot(part, entry))
                         for name, part, entry in L.recorded()]
        shapes.update({name: (N, m, sl.stop - sl.start) for name, _, sl in self.recorded})
        try:
            self.data = {k: np.zeros(s) for k, s in shapes.items()}
        except MemoryError:
            need = sum(math.prod(s) for s in shapes.values()) * 8
            raise SimulationError(f"cannot allocate the recorded data ({need / 1024 ** 3:.3g} "
                                  f"GiB for {N} samples of {m} agents)", "raise "
                                  "--record-every or simulation.record_every, or lower "
                                  "--t-final") from None
        self.run, self.n, self.dt, self.samples = run, n, sim.dt, samples
        self.source = {"out": run.out, "state": run.S, "consts": run.C}
        self.done_k = self.steps_done = 0         # the last sample taken and its step

    def take(self, k: int, step: int) -> None:
        data, n, xd_out = self.data, self.n, self.run.xd_out
        data["t"][k] = step * self.dt
        data["xd"][k] = xd_out[:n]
        data["xd_dot"][k] = xd_out[n:]
        if self.form_a:
            data["qd"][k] = self.run.sd
        for name, part, sl in self.recorded:
            data[name][k] = self.source[part][:, sl]
        self.done_k, self.steps_done = k, step
