"""The multi-agent simulation: set-up, the recorded loop over the engine, partial results.

``simulate`` runs named steps: ``_set_up`` (artifact, invertibility check, delta, engine),
``_stiffness`` and the turn-rate check (preflight.py: Advice), ``_first_outputs`` (t = 0),
the closed loop's checks at t = 0 (closedloop.py: stiffness; transient.py: demand and
Lyapunov parts), a ``Record`` (record.py), ``_loop`` (which returns a StopReason,
outcome.py, and checks the closed loop at recorded samples) and the Summary
(runtime/summary.py); every Advice then proposes one step (outcome.unify_steps). With
``check_dt`` the run is repeated at dt/2 and one ulp off (dtcheck.py).

The plant is the spec's own physical model (form A: kinematics and dynamics with each agent's
true parameters and the disturbance signals) or the chained system with phi (form B); the
controller sees the plant's true chained velocity. The leader is integrated in the same RK4.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..artifacts.cache import Artifact
from ..codegen import abi
from ..codegen.layout import Layout
from ..errors import BuildError, Interruption, SimulationError, SpecError
from ..model.spec import Spec
from ..model.vocabulary import require_law
from .summary import Summary, summarise
from .engine import NONFINITE, OK, OUTSIDE, load_functions
from .engines import make_engine
from .exchange import net_setup
from .network import message_count
from .graph import CSRGraph, build_csr
from .initial import constants, globals_vector, heading_notes, initial_state
from .outcome import Advice, Outcome, StopKind, StopReason, unify_steps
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
    #: the one step every warning and error of the run proposes (None: no check asks for
    #: a smaller one)
    suggested_dt: float | None = None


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
             progress_stream=None, check_dt: bool = False) -> SimulationResult:
    """Run the spec's scenario; returns the recorded data whether or not it completed
    (``complete`` is False after a non-finite state or an interruption).

    SIGINT and SIGTERM are recorded while the run is set up and acted on between two engine
    calls of about CALL_SECONDS each: during the leader pre-pass (delta: auto) they raise
    Interruption (nothing has been recorded yet); in the main loop they end the run with
    the data up to the step reached, that step's state included.

    ``check_dt``: a complete run is repeated at dt/2 (same recording times) and at dt with
    the initial state moved by one ulp; the summary's ``dt_check`` holds the step-error
    estimate (runtime/dtcheck.py)."""
    with SignalLatch() as latch:
        res = _simulate(spec, law, backend, artifact, threads, quiet, progress_stream, latch)
        if check_dt:
            res = _check_dt(res, spec, law, threads, latch)
        return res


def _check_dt(res: SimulationResult, spec, law, threads, latch) -> SimulationResult:
    """The run with summary.dt_check (and its rounding warning) added."""
    from dataclasses import replace

    from .dtcheck import dt_check, dt_check_warning
    law = law or spec.controller.law
    sim = spec.simulation
    if not res.complete:
        check = {"max_error_estimate": None, "agents": {}, "t_worst": None,
                 "note": "not checked: the run did not complete"}
    else:
        try:
            half_spec = spec.with_simulation(dt=sim.dt / 2, record_every=2 * sim.record_every)
        except SpecError as exc:
            check = {"max_error_estimate": None, "agents": {}, "t_worst": None,
                     "note": f"not checked: the run at dt/2 is too large ({exc.message})"}
        else:
            half = _simulate(half_spec, law, None, res.artifact, threads, True, None, latch)
            nudged = _simulate(spec, law, None, res.artifact, threads, True, None, latch,
                               nudge=True)
            check = dt_check(spec, res.artifact.manifest.layout(law), res.data, half.data,
                             half.complete, nudged.data if nudged.complete else None, sim.dt)
    warn = dt_check_warning(check)
    warnings = res.summary.warnings + ((warn,) if warn else ())
    return replace(res, summary=replace(res.summary, dt_check=check, warnings=warnings))


def _simulate(spec, law, backend, artifact, threads, quiet, progress_stream,
              latch: SignalLatch, nudge: bool = False) -> SimulationResult:
    """Set the run up, advise before it, run the loop, advise after it and summarise."""
    if not 1 <= int(threads) <= max_threads():
        raise SpecError("threads", f"must be between 1 and {max_threads()} (the usable "
                        f"cores times {THREADS_PER_CORE}), got {threads}",
                        "give e.g. threads = 2")
    law = law or spec.controller.law
    require_law(spec.form, law, "law", getattr(spec.model, "dynamics_given", True))
    run = _set_up(spec, law, backend, artifact, threads, latch)
    stiff = _stiffness(run)
    advice, watch = _start(run, stiff, nudge)
    rec = Record(run)
    rec.take(0, 0)
    stop, wall = _loop(run, rec, latch, _progress(spec.simulation.steps, quiet,
                                                  progress_stream), watch)
    counts = _net_counts(run, rec.steps_done)
    run.eng = None        # the engine's work array and copies go before the checks that follow
    data = rec.data if stop.complete else {k: v[:rec.done_k + 1] for k, v in rec.data.items()}
    artifact = run.artifact
    beta_step, advice, one_dt = _advice_after(run, watch, advice, data, stop)
    delta, steps_done = run.delta, rec.steps_done
    closed_loop = None if watch is None else watch.to_dict()
    _release(run)         # the loop's arrays go before the summary's temporaries come
    try:
        summary = summarise(spec, law, data, steps_done, wall, stop.complete, stop.text,
                            artifact.backend, str(artifact.path), delta, stiff,
                            [a.text for a in advice] + heading_notes(spec), int(threads),
                            list(artifact.manifest.flags), max_beta_step=beta_step,
                            closed_loop=closed_loop, **counts)
    except MemoryError:
        raise SimulationError(f"not enough memory to summarise {data['t'].size} samples of "
                              f"{spec.m} agents", "raise --record-every or "
                              "simulation.record_every, or lower --t-final") from None
    return SimulationResult(data, summary, stop, stiff, artifact, advice, one_dt)


def _start(run: _Run, stiff, nudge: bool):
    """The outputs at t = 0 (one ulp up for --check-dt's rounding run) and the advice they
    give before the loop (stiffness, beta's turn rate, the closed loop, the transient);
    returns the advice and the closed-loop checks."""
    spec = run.spec
    advice = [a for a in (stiff.advice(),) if a is not None]
    res = _first_outputs(run)
    if nudge:                             # --check-dt's rounding run: one ulp up
        run.S[:] = np.nextafter(run.S, np.inf)
        res = run.eng.run(0, 0, run.S, run.sd, run.out, run.xd_out, run.xd_max)
    if res.status == OK and spec.m:
        turn = _beta_rate(run.artifact, run.fns, spec, run.L, run.graph, run.S, run.C,
                          run.glob, run.out, run.xd_out)
        advice += [a for a in (turn_rate_advice(turn, run.dt, spec.simulation.t_final),)
                   if a is not None]
    if res.status != OK:
        raise SimulationError("the initial state gives a non-finite control",
                              "check the initial states and eps")
    watch = _closed_loop(run)
    if watch is not None:
        first = watch.at(0)
        if first is not None and first.beyond:
            advice.append(_closed_loop_advice(run, first))
        advice += transient_advice(run, watch)
    return advice, watch


def _advice_after(run: _Run, watch, advice, data, stop):
    """The advice the loop adds (beta's largest step, a closed loop that passed RK4's
    boundary later), merged into one proposed step; returns beta's largest step, the advice
    and that step."""
    spec = run.spec
    beta_step, beta_t = _beta_steps(run, _before_failure(data, stop)) if spec.m else (0.0, 0.0)
    late = turn_step_advice(beta_step / run.dt, run.dt, beta_t)
    if late is not None and not any(a.cause == "turn rate" for a in advice):
        advice.append(late)
    if watch is not None and watch.peak is not None and watch.peak.beyond and \
            not any(a.cause == "closed loop" for a in advice):
        advice.append(_closed_loop_advice(run, watch.peak))    # passed later, and went on
    extra = ()
    if watch is not None:
        cause = watch.onset or (watch.peak if watch.peak is not None and watch.peak.beyond
                                else None)
        extra = () if cause is None else (cause.step_that_holds(),)
    advice, one_dt = unify_steps(advice, run.dt, spec.simulation.t_final, extra)
    return beta_step, advice, one_dt


def _release(run: _Run) -> None:
    """Drop the run's state, constants, outputs and graph (its engine went after the loop):
    the recorded data holds what the run produced, and ``run`` stays referenced (the
    recorder, the closed-loop watch) until the caller returns."""
    run.S = run.C = run.out = None
    run.graph = None


def _before_failure(data: dict, stop: StopReason) -> dict:
    """The samples a check of the run's transient may use: a failed run's without the
    states that were already blowing up (after the onset of a step too large, or the last
    finite state of another failure)."""
    if not stop.kind.failure or data["t"].size < 2:
        return data
    t = data["t"]
    keep = int(np.searchsorted(t, stop.t, side="right")) if stop.kind is StopKind.STEP \
        else t.size - 1
    keep = max(1, keep)
    return {k: v[:keep] for k, v in data.items()}


def _closed_loop(run):
    """The run's closed-loop checks (runtime/closedloop.py), None without agents or when
    the artifact has no closed-loop function."""
    from .closedloop import ClosedLoop, load_closed_loop
    if not run.spec.m:
        return None
    fn = load_closed_loop(run.artifact, run.law)
    return None if fn is None else ClosedLoop(run, fn)


def _closed_loop_advice(run, s) -> Advice:
    return Advice("closed loop", s.dt_rho, s.rho, s.step_that_holds(), t=s.t,
                  agent=run.spec.agents.names[s.agent], mode=s.mode, boundary=s.boundary)


def transient_advice(run, watch) -> list[Advice]:
    """The transient's cost at t = 0 (runtime/transient.py): warnings, and the per-agent
    figures kept on ``watch.transient`` for the summary."""
    from .transient import transient
    rows, notes = transient(run, watch)
    watch.transient = rows
    return [Advice("transient", 0.0, 0.0, run.dt, note=n) for n in notes]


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
    """Take the artifact, refuse singular dynamics, find delta and make the engine."""
    sim = spec.simulation
    dt, steps = sim.dt, sim.steps
    if artifact is None:                 # the runtime runs artifacts, it never builds one
        raise BuildError("no artifact to run", "build it first: chainsym.build(spec), or call "
                         "chainsym.simulate, which builds on a miss")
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

#: the last finite state is kept for teams whose state has at most this many numbers: a
#: copy of S before each engine call (about CALL_SECONDS of work) lets a failing call be
#: run again up to the step before the failure
SNAPSHOT_NUMBERS = 1 << 20
#: the closed-loop checks run at about this many of the recorded samples, evenly spread,
#: and at every sample once dt * rho has come within HOT_RATIO of RK4's boundary
WATCH_SAMPLES = 32
HOT_RATIO = 0.3
#: the run is stopped when RK4's amplification of the worst mode beyond its own growth,
#: |R(dt lambda)| / exp(dt Re lambda) per step, accumulated over consecutive checked samples
#: beyond the boundary (each counting the steps since the previous check, at most
#: GROWTH_STEPS of them; a check inside the boundary starts the sum again), passes
#: exp(GROWTH_LIMIT), or at once when dt * rho is beyond FAR_RATIO times the boundary: a
#: brief excursion just past the boundary is survived (the car-like robot at dt = 1e-6
#: passes 1.08 times it and completes)
#: The stop also needs the agent's state to have grown BLOWUP-fold since the first check
#: beyond: a mode the closed loop's own nonlinearity holds (a boundary layer, a lossy
#: exchange, beta turning) chatters without diverging and is reported, not stopped.
GROWTH_LIMIT = math.log(1e6)
GROWTH_STEPS = 16
FAR_RATIO = 2.0
BLOWUP = 10.0
#: once dt * rho is within HOT_RATIO of the boundary the checks come HOT_FACTOR times as
#: often
HOT_FACTOR = 8


class _StepWatch:
    """The closed-loop checks at recorded samples (see GROWTH_LIMIT): about WATCH_SAMPLES of
    them, HOT_FACTOR times as often once dt * rho is near RK4's boundary, and the stop when
    the amplification beyond it has been confirmed by the agent's own growth."""

    def __init__(self, run: _Run, watch, n_samples: int):
        self.run, self.watch, self.last_k = run, watch, n_samples - 1
        self.stride = max(1, -(-(n_samples - 1) // WATCH_SAMPLES))
        self.hot_stride = max(1, self.stride // HOT_FACTOR)
        self.hot, self.growth, self.checked, self.size0 = False, 0.0, 0, math.inf

    def check(self, k: int, target: int) -> StopReason | None:
        """At sample k (step ``target``): the stop, when the step has lost RK4's stability."""
        watch = self.watch
        if watch is None or not (k % (self.hot_stride if self.hot else self.stride) == 0
                                 or k == self.last_k):
            return None
        st = watch.at(target)
        if st is None:
            return None
        S = self.run.S
        self.hot = st.ratio > HOT_RATIO
        # RK4's own amplification beyond the boundary, over consecutive checks
        if st.beyond and self.growth == 0.0:
            self.size0 = float(np.max(np.abs(S[st.agent])))
        self.growth = (self.growth + min(target - self.checked, GROWTH_STEPS) * st.growth()
                       if st.beyond else 0.0)
        self.checked = target
        # ... confirmed by the agent's state: a mode held by the closed loop's own
        # nonlinearity (sat(s / phi), a lossy exchange, beta's turning) chatters
        # without growing, and the run goes on (the peak is reported)
        if (self.growth > GROWTH_LIMIT or st.ratio > FAR_RATIO) and \
                float(np.max(np.abs(S[st.agent]))) > BLOWUP * max(1.0, self.size0):
            return _step_stop(self.run, watch.onset or st)
        return None


def _failure_stop(run: _Run, rec: Record, watch, res, k: int, step: int,
                  snapshot) -> tuple[StopReason, int]:
    """The stop of a failing engine call (outside the domain, non-finite, an evaluation
    error) and the step reached: with a ``snapshot`` of the call's starting state, the call
    is run again up to the step before the failure and that last finite state recorded."""
    spec, m, dt = run.spec, run.spec.m, run.dt
    S, sd = run.S, run.sd
    who = spec.agents.names[res.bad_agent] if 0 <= res.bad_agent < m else "leader"
    tbad = (res.bad_step if res.bad_step >= 0 else step) * dt
    if res.status == OUTSIDE:
        stop = StopReason(StopKind.OUTSIDE, tbad, who, _outside(run, S, res.bad_agent))
    else:
        kind = StopKind.NONFINITE if res.status == NONFINITE else StopKind.EVALUATION
        stop = StopReason(kind, tbad, who)
    onset = None
    if snapshot is not None and res.bad_step > step:
        S0, sd0 = snapshot
        onset = _onset(run, watch, S0, sd0, step, res.bad_step - 1)
        S[:], sd[:] = S0, sd0
        last = res.bad_step - 1
        again = run.eng.run(step, last - step, S, sd, run.out, run.xd_out, run.xd_max)
        if again.status == OK:
            step = last
            if step > rec.samples[rec.done_k]:
                rec.take(k, step)
    return _explain(run, watch, stop, step, onset), step


def _loop(run: _Run, rec: Record, latch: SignalLatch, bar,
          watch=None) -> tuple[StopReason, float]:
    """Integrate from sample to sample; returns why the loop stopped and its wall time.

    Python is entered between engine calls only: one call per recorded sample, a long gap
    between samples cut into calls of about CALL_SECONDS each (see _Pacer). A signal stops
    the loop at the step reached, which is recorded. A failing call (non-finite state,
    outside model.domain) is run again from a copy of its starting state up to the step
    before the failure, whose state (the last finite one) is recorded (_failure_stop); the
    closed-loop checks (``watch``) at recorded samples stop the run when dt * rho passes
    RK4's boundary, and name the step as the cause of a failure they explain (_StepWatch)."""
    eng, S, sd = run.eng, run.S, run.sd
    samples = rec.samples
    stop = StopReason(StopKind.COMPLETE, samples[-1] * run.dt)
    step = 0                  # the step the state S (and out, xd_out) is at
    res = None
    pace = _Pacer(20_000 // max(1, run.spec.m))
    net = run.spec.network
    keep = S.size <= SNAPSHOT_NUMBERS and not (net is not None and net.exchanges)
    snapshot = None
    checks = _StepWatch(run, watch, len(samples))
    t0 = time.perf_counter()
    try:
        for k in range(1, len(samples)):
            target = samples[k]
            while step < target and not latch.pending:
                nst = min(pace.n, target - step)
                if keep:
                    snapshot = S.copy(), sd.copy()
                t1 = time.perf_counter()
                res = eng.run(step, nst, S, sd, run.out, run.xd_out, run.xd_max)
                pace.update(nst, time.perf_counter() - t1)
                if res.status != OK:
                    break
                step += nst
                if bar is not None:
                    bar.update(nst)
            if res is not None and res.status != OK:
                stop, step = _failure_stop(run, rec, watch, res, k, step, snapshot)
                break
            if step < target:                     # a signal: stop at the step reached
                stop = StopReason(StopKind(latch.take()), step * run.dt)
                if step > samples[rec.done_k]:    # out, xd_out hold the outputs at `step`
                    rec.take(k, step)
                break
            rec.take(k, target)
            stepped = checks.check(k, target)
            if stepped is not None:
                stop = stepped
                break
    finally:
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
    run.step = step
    return stop, wall


def _step_stop(run: _Run, st, symptom: str | None = None) -> StopReason:
    detail = (f"{st.mode}: dt * rho = {st.dt_rho:.3g} (rho {st.rho:.3g}/s) is beyond RK4's "
              f"stable boundary {st.boundary:.3g}")
    return StopReason(StopKind.STEP, st.t, run.spec.agents.names[st.agent], detail, symptom)


def _explain(run: _Run, watch, stop: StopReason, step: int, onset=None) -> StopReason:
    """A failure the closed-loop check explains (dt * rho beyond RK4's boundary before it,
    at ``onset`` or at the last finite state ``step``) becomes a STEP stop naming the
    onset and keeping the engine's finding as a symptom."""
    if watch is None:
        return stop
    st = watch.onset or onset or watch.at(step)
    if st is None or not st.beyond:
        return stop
    watch.onset = st
    if watch.peak is None or st.ratio > watch.peak.ratio:
        watch.peak = st
    return _step_stop(run, st, stop.text)


def _onset(run: _Run, watch, S0: np.ndarray, sd0: np.ndarray, step0: int, last: int):
    """The first step in (step0, last] at which dt * rho is beyond RK4's boundary (found by
    bisection, running the engine again from the copy (S0, sd0) at step0), as a Stiff; None
    when it is not beyond at ``last`` either. The engine's buffers are left to the caller."""
    if watch is None or last <= step0:
        return None
    S, sd = run.S, run.sd

    def probe(p: int):
        S[:], sd[:] = S0, sd0
        if run.eng.run(step0, p - step0, S, sd, run.out, run.xd_out, run.xd_max).status != OK:
            return None
        return watch.probe(p)

    top = probe(last)
    if top is None or not top.beyond:
        return None
    lo, hi = step0, last                  # beyond at hi, not known to be at lo
    found = top
    for _ in range(64):
        if hi - lo <= 1:
            break
        mid = (lo + hi) // 2
        st = probe(mid)
        if st is not None and st.beyond:
            hi, found = mid, st
        else:
            lo = mid
    return found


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
