"""The multi-agent simulation: set-up, the recorded loop over the engine, partial results.

``simulate`` runs named steps: ``_set_up`` (artifact, invertibility check, delta, engine),
``_stiffness`` and the turn-rate check (preflight.py: Advice), ``_first_outputs`` (t = 0),
a ``Record`` (record.py), ``_loop`` (which returns a StopReason, outcome.py) and the
Summary (report/summary.py).

The plant is the spec's own physical model (form A: kinematics and dynamics with each agent's
true parameters and the disturbance signals) or the chained system with phi (form B); the
controller sees the plant's true chained velocity. The leader is integrated in the same RK4.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..artifacts.cache import Artifact, generate
from ..codegen import abi
from ..codegen.layout import Layout
from ..errors import Interruption, SimulationError, SpecError
from ..model.spec import Spec
from ..model.vocabulary import require_law
from ..report.summary import Summary, summarise
from .engine import NONFINITE, OK, OUTSIDE, load_functions, make_engine
from .exchange import net_setup
from .network import message_count
from .graph import CSRGraph, build_csr
from .initial import constants, globals_vector, heading_notes, initial_state
from .outcome import Advice, Outcome, StopKind, StopReason
from .preflight import (Stiffness, check_agents, check_invertible, column_blocks,
                        stiffness_estimate, turn_rate_advice, turn_step_advice)
from .turns import beta_rate as _beta_rate, beta_steps as _beta_steps
from .record import Record
from .signals import SignalLatch

#: seconds of work per engine call: SIGINT and SIGTERM are acted on between two calls
CALL_SECONDS = 0.2
#: --threads beyond the usable cores times this are refused (OpenMP fails or crashes on
#: tens of thousands of threads, and more threads than cores only slow a run down)
THREADS_PER_CORE = 4

def max_threads() -> int:
    """The largest thread count a run accepts: the usable cores times THREADS_PER_CORE."""
    return max(1, len(os.sched_getaffinity(0))) * THREADS_PER_CORE

class _Pacer:
    """Step counts for engine calls that each take about CALL_SECONDS: the first call is
    small, each later one is sized from the speed measured so far (growing at most 8-fold
    per call), so a signal is acted on within about CALL_SECONDS whatever the team size."""

    def __init__(self, first: int, seconds: float = CALL_SECONDS):
        self.n = max(1, int(first))
        self.seconds = seconds

    def update(self, nsteps: int, elapsed: float) -> None:
        want = nsteps * self.seconds / max(elapsed, 1e-6)
        self.n = max(1, int(min(want, max(self.n, nsteps) * 8)))

@dataclass
class SimulationResult(Outcome):
    """A run's recorded arrays, its summary, why it stopped and the advice given before it."""

    data: dict[str, np.ndarray]
    summary: Summary
    stop: StopReason
    stiffness: Stiffness | None = None
    artifact: Artifact | None = None
    advice: list[Advice] = field(default_factory=list)


def _empty_graph() -> CSRGraph:
    z = np.zeros(0, dtype=np.int64)
    return CSRGraph(0, np.zeros(1, dtype=np.int64), z, np.zeros(0), np.zeros(0))

def leader_velocity_bound(artifact: Artifact, law: str, L: Layout, spec: Spec, steps: int,
                          dt: float, glob: np.ndarray,
                          latch: SignalLatch | None = None) -> np.ndarray:
    """delta: auto = max over the grid times t_i = i dt (i = 0..steps) of |x_d'(t_i)|.

    The leader is integrated in calls of about CALL_SECONDS each; a signal recorded by
    ``latch`` stops the pass between two calls (Interruption, naming the time reached)."""
    eng = make_engine(artifact, law, L, _empty_graph(), np.zeros((0, L.nc)), glob, dt)
    sd = np.array(spec.leader.init, dtype=float)
    mx = np.zeros(L.n)
    S, out, xd_out = np.zeros((0, L.ns)), np.zeros((0, L.nout)), np.zeros(2 * L.n)
    pace = _Pacer(10_000)
    step = 0
    res = eng.run(0, 0, S, sd, out, xd_out, mx)
    while res.status == OK and step < steps:
        if latch is not None and latch.pending:
            name = latch.take()
            raise Interruption(name, f"interrupted by {name} during the leader pre-pass of "
                               f"delta: auto, at t = {step * dt:.6g} s of {steps * dt:.6g} s; "
                               "nothing was written", "give controller.delta to skip the "
                               "pre-pass")
        nst = min(pace.n, steps - step)
        t0 = time.perf_counter()
        res = eng.run(step, nst, S, sd, out, xd_out, mx)
        pace.update(nst, time.perf_counter() - t0)
        step += nst
    if res.status != OK or not np.all(np.isfinite(mx)):
        raise SimulationError("the leader trajectory is not finite over the run",
                              "check leader.velocities and simulation.t_final")
    return mx

def simulate(spec: Spec, law: str | None = None, backend: str = "compiled",
             artifact: Artifact | None = None, threads: int = 1, quiet: bool = True,
             progress_stream=None) -> SimulationResult:
    """Run the spec's scenario; returns the recorded data whether or not it completed
    (``complete`` is False after a non-finite state or an interruption).

    SIGINT and SIGTERM are recorded while the run is set up and acted on between two engine
    calls of about CALL_SECONDS each: during the leader pre-pass (delta: auto) they raise
    Interruption (nothing has been recorded yet); in the main loop they end the run with
    the data up to the step reached, that step's state included."""
    with SignalLatch() as latch:
        return _simulate(spec, law, backend, artifact, threads, quiet, progress_stream, latch)

def _simulate(spec, law, backend, artifact, threads, quiet, progress_stream,
              latch: SignalLatch) -> SimulationResult:
    if not 1 <= int(threads) <= max_threads():
        raise SpecError("threads", f"must be between 1 and {max_threads()} (the usable "
                        f"cores times {THREADS_PER_CORE}), got {threads}",
                        "give e.g. threads = 2")
    law = law or spec.controller.law
    require_law(spec.form, law, "law", getattr(spec.model, "dynamics_given", True))
    run = _set_up(spec, law, backend, artifact, threads, latch)
    stiff = _stiffness(run)
    advice = [a for a in (stiff.advice(),) if a is not None]
    res = _first_outputs(run)
    if res.status == OK and spec.m:
        turn = _beta_rate(run.artifact, run.fns, spec, run.L, run.graph, run.S, run.C,
                          run.glob, run.out, run.xd_out)
        advice += [a for a in (turn_rate_advice(turn, run.dt, spec.simulation.t_final),)
                   if a is not None]
    rec = Record(run)
    if res.status != OK:
        raise SimulationError("the initial state gives a non-finite control",
                              "check the initial states and eps")
    rec.take(0, 0)
    stop, wall = _loop(run, rec, latch, _progress(spec.simulation.steps, quiet,
                                                  progress_stream))
    data = rec.data if stop.complete else {k: v[:rec.done_k + 1] for k, v in rec.data.items()}
    artifact = run.artifact
    beta_step, beta_t = _beta_steps(run, data) if spec.m else (0.0, 0.0)
    late = turn_step_advice(beta_step / run.dt, run.dt, beta_t)
    if late is not None and not any(a.cause == "turn rate" for a in advice):
        advice.append(late)
    try:
        summary = summarise(spec, law, data, rec.steps_done, wall, stop.complete, stop.text,
                            artifact.backend, str(artifact.path), run.delta, stiff,
                            [a.text for a in advice] + heading_notes(spec), int(threads),
                            list(artifact.manifest.flags), max_beta_step=beta_step,
                            **_net_counts(run, rec.steps_done))
    except MemoryError:
        raise SimulationError(f"not enough memory to summarise {data['t'].size} samples of "
                              f"{spec.m} agents", "raise --record-every or "
                              "simulation.record_every, or lower --t-final") from None
    return SimulationResult(data, summary, stop, stiff, artifact, advice)

@dataclass
class _Run:
    """A run set up: the layout, graph, constants, globals, engine and its buffers; ``S``
    (and ``out``, ``xd_out``) are at step ``step``."""

    spec: Spec
    law: str
    artifact: Artifact
    L: Layout
    graph: CSRGraph
    C: np.ndarray
    fns: dict
    glob: np.ndarray
    delta: np.ndarray
    S: np.ndarray
    sd: np.ndarray
    eng: object
    out: np.ndarray
    xd_out: np.ndarray
    xd_max: np.ndarray
    step: int = 0

    @property
    def dt(self) -> float:
        return self.spec.simulation.dt

def _set_up(spec: Spec, law: str, backend: str, artifact: Artifact | None, threads: int,
            latch: SignalLatch) -> _Run:
    """Build or take the artifact, refuse singular dynamics, find delta and make the engine."""
    sim = spec.simulation
    dt, steps = sim.dt, sim.steps
    artifact = artifact or generate(spec, backend=backend)
    L = artifact.manifest.layout(law)
    n, m = spec.n, spec.m
    graph = build_csr(spec.graph, m)
    C = constants(spec, L)
    man = artifact.manifest
    fns = load_functions(artifact, ["matrices", man.stage_functions(law)["gam"],
                                    man.stage_functions("kinematic")["mid"]])
    check_invertible(spec, L, C, fns)
    glob = globals_vector(spec, L)
    _stop_early(latch, "while the run was set up")
    if spec.controller.delta is not None:
        delta = np.array(spec.controller.delta, dtype=float)
    else:
        delta = leader_velocity_bound(artifact, law, L, spec, steps, dt, glob, latch)
    glob[L.slot("globals", "delta")] = delta
    S = initial_state(spec, L)
    sd = np.array(spec.leader.init, dtype=float)
    eng = make_engine(artifact, law, L, graph, C, glob, dt, threads=threads,
                      domain=abi.domain_checks(spec.model, L),
                      network=net_setup(spec, graph))
    return _Run(spec, law, artifact, L, graph, C, fns, glob, delta, S, sd, eng,
                np.zeros((m, L.nout)), np.zeros(2 * n), np.zeros(n))

def _stiffness(run: _Run) -> Stiffness:
    """The stiffness estimate, with gamma at the initial state (its largest over the
    agents; over ``check_agents`` of a large team: those with the largest states)."""
    spec, law, artifact = run.spec, run.law, run.artifact
    n, m = spec.n, spec.m
    gam_f = run.fns[artifact.manifest.stage_functions(law)["gam"]]
    idx = check_agents(m, np.abs(run.S).max(axis=1)) if m else None
    S, C = (run.S, run.C) if idx is None else (run.S[idx], run.C[idx])
    gmax = np.full(n, -np.inf) if m else np.zeros(n)
    for j0, j1 in column_blocks(S.shape[0]):
        K = j1 - j0
        zeros = np.zeros((n, K))
        gam0 = np.asarray(gam_f.map(K)(*abi.stage_args(
            s=S[j0:j1].T, e=zeros, ed=zeros, t=np.zeros((1, K)), c=C[j0:j1].T,
            g=np.tile(run.glob[:, None], (1, K)))))
        gmax = np.maximum(gmax, np.max(gam0, axis=1))
    return stiffness_estimate(run.graph, gmax, run.delta,
                              spec.controller.decay, spec.controller.floor,
                              spec.simulation.t_final, run.dt)

def _first_outputs(run: _Run):
    """The outputs at t = 0 (a call of no steps); with initial_velocity: matched the
    dynamic laws start at the commanded velocity."""
    L = run.L
    res = run.eng.run(0, 0, run.S, run.sd, run.out, run.xd_out, run.xd_max)
    if run.spec.simulation.initial_velocity == "matched" and L.dynamic:
        run.S[:, L.slot("state", "u")] = run.out[:, L.slot("out", "u_cmd")]
        res = run.eng.run(0, 0, run.S, run.sd, run.out, run.xd_out, run.xd_max)
    return res

def _loop(run: _Run, rec: Record, latch: SignalLatch, bar) -> tuple[StopReason, float]:
    """Integrate from sample to sample; returns why the loop stopped and its wall time.

    Python is entered between engine calls only: one call per recorded sample, a long gap
    between samples cut into calls of about CALL_SECONDS each (see _Pacer). A signal stops
    the loop at the step reached, which is recorded."""
    spec, eng, dt, m = run.spec, run.eng, run.dt, run.spec.m
    S, sd, out, xd_out, xd_max = run.S, run.sd, run.out, run.xd_out, run.xd_max
    samples = rec.samples
    stop = StopReason(StopKind.COMPLETE, samples[-1] * dt)
    step = 0                  # the step the state S (and out, xd_out) is at
    res = None
    pace = _Pacer(20_000 // max(1, m))
    t0 = time.perf_counter()
    try:
        for k in range(1, len(samples)):
            target = samples[k]
            while step < target and not latch.pending:
                nst = min(pace.n, target - step)
                t1 = time.perf_counter()
                res = eng.run(step, nst, S, sd, out, xd_out, xd_max)
                pace.update(nst, time.perf_counter() - t1)
                if res.status != OK:
                    break
                step += nst
                if bar is not None:
                    bar.update(nst)
            if res is not None and res.status != OK:
                who = (spec.agents.names[res.bad_agent] if 0 <= res.bad_agent < m
                       else "leader")
                tbad = (res.bad_step if res.bad_step >= 0 else step) * dt
                if res.status == OUTSIDE:
                    stop = StopReason(StopKind.OUTSIDE, tbad, who,
                                      _outside(run, S, res.bad_agent))
                    break
                kind = StopKind.NONFINITE if res.status == NONFINITE else StopKind.EVALUATION
                stop = StopReason(kind, tbad, who)
                break
            if step < target:                     # a signal: stop at the step reached
                stop = StopReason(StopKind(latch.take()), step * dt)
                if step > samples[rec.done_k]:    # out, xd_out hold the outputs at `step`
                    rec.take(k, step)
                break
            rec.take(k, target)
    finally:
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
    run.step = step
    return stop, wall


def _outside(run: _Run, S: np.ndarray, j: int) -> str:
    """Which variable of agent j's state S[j] is outside model.domain, for the message."""
    for k, lo, hi, name in abi.domain_checks(run.spec.model, run.L):
        v = S[j, k]
        if not lo <= v <= hi:
            return f"{name} = {v:.6g} is not in [{lo:g}, {hi:g}]"
    return "a variable outside model.domain"


def _net_counts(run: _Run, steps_done: int) -> dict:
    """The network exchange's messages over the steps done and those the engine counted as
    lost (none without the network exchange)."""
    net = run.spec.network
    if net is None or not net.exchanges:
        return {}
    return {"messages_lost": int(run.eng.lost), "messages": message_count(run.spec, steps_done)}


def _stop_early(latch: SignalLatch, when: str) -> None:
    """Raise Interruption for a signal recorded before anything was recorded."""
    if latch.pending:
        name = latch.take()
        raise Interruption(name, f"interrupted by {name} {when}; nothing was written")

def _progress(total: int, quiet: bool, stream):
    stream = stream or sys.stderr
    if quiet or not getattr(stream, "isatty", lambda: False)():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="step", file=stream, dynamic_ncols=True, leave=False)
