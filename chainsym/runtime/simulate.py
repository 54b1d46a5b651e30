"""The multi-agent simulation: set-up, the recorded loop over the engine, partial results.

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

from ..artifacts.cache import Artifact, generate
from ..codegen import abi
from ..codegen.layout import Layout
from ..errors import Interruption, SimulationError, SpecError
from ..model.spec import FormA, Spec
from ..model.vocabulary import require_law
from .engine import NONFINITE, OK, load_functions, make_engine
from .graph import CSRGraph, build_csr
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
class Stiffness:
    rate: float                 # estimated fastest closed-loop rate (1/s)
    dt_rate: float              # dt * rate; RK4's real-axis limit is about 2.785
    suggested_dt: float
    suggested_floor: float | None
    ok: bool

    def message(self, dt: float) -> str:
        text = (f"stiffness: dt * rate = {self.dt_rate:.2f} (rate {self.rate:.3g}/s) is beyond "
                f"RK4's stable range (~2.5); try --dt {self.suggested_dt:.2g}")
        if self.suggested_floor is not None:
            text += f" or controller.smoothing.floor >= {self.suggested_floor:.2g}"
        return text


@dataclass
class SimulationResult:
    data: dict[str, np.ndarray]
    summary: dict
    complete: bool
    reason: str | None = None
    stiffness: Stiffness | None = None
    artifact: Artifact | None = None
    warnings: list[str] = field(default_factory=list)


def initial_state(spec: Spec, L: Layout) -> np.ndarray:
    S = np.zeros((spec.m, L.ns))
    q, beta = L.slot("state", "q"), L.slot("state", "beta")
    for j, a in enumerate(spec.agents):
        S[j, q] = a.init
        S[j, beta] = a.beta0
        if L.law == "adaptive":
            S[j, L.slot("state", "a_hat")] = a.a_hat0
    return S


def constants(spec: Spec, L: Layout) -> np.ndarray:
    C = np.zeros((spec.m, L.nc))
    ctl = spec.controller
    slot = {name: L.slot("consts", name) for name, _ in L.entries("consts")}
    for j, a in enumerate(spec.agents):
        C[j, slot["params"]] = a.parameters
        C[j, slot["eps"]] = a.eps
        C[j, slot["K"]] = ctl.K[:2] if ctl.K else 0.0
        if L.p:
            C[j, slot["Gamma"]] = ctl.Gamma
            C[j, slot["a_bar"]] = a.a_bar
        C[j, slot["gamma_a"]] = ctl.gamma_a
    return C


def globals_vector(spec: Spec, L: Layout, delta: np.ndarray | None = None) -> np.ndarray:
    """g = [decay, floor, delta] (delta 0 until known)."""
    g = np.zeros(L.ng)
    g[L.slot("globals", "decay")] = spec.controller.decay
    g[L.slot("globals", "floor")] = spec.controller.floor
    if delta is not None:
        g[L.slot("globals", "delta")] = delta
    return g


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


#: configurations sampled per parameter set by ``check_invertible`` (q in [-2, 2], seed 0)
INVERTIBILITY_SAMPLES = 256


def check_invertible(artifact: Artifact, spec: Spec, L: Layout, C: np.ndarray,
                     fns: dict) -> None:
    """The dynamic laws solve with M~(q) and B~(q): refuse a team for which either is singular
    somewhere in the sampled configurations (q in [-2, 2] and the agents' initial states,
    with every agent's own parameters). A determinant that changes sign between samples
    vanishes in between, where the law would divide by zero (e.g. a B(q) with a cos(theta)
    row is singular at theta = pi/2)."""
    f = fns.get("matrices")
    if not L.dynamic or f is None or spec.m == 0:
        return
    P = C[:, :L.n_params]
    if np.all(P == P[0]):
        params, first = P[:1], np.array([0])
    else:
        params, first = np.unique(P, axis=0, return_index=True)
    K = INVERTIBILITY_SAMPLES
    rng = np.random.default_rng(0)
    Q = rng.uniform(-2.0, 2.0, (L.nq, K))
    Q[:, 0] = spec.agents[0].init[:L.nq]
    names = spec.model.configuration
    for k, j in sorted(enumerate(first), key=lambda kj: kj[1]):
        Qj = Q.copy()
        Qj[:, 0] = spec.agents[j].init[:L.nq]
        z2, zq = np.zeros((2, K)), np.zeros((L.nq, K))
        out = f.map(K)(Qj, z2, zq, z2, z2, np.tile(params[k][:, None], (1, K)))
        for label, idx, path in (("B~", 3, "model.dynamics.input_matrix"),
                                 ("M~", 0, "model.dynamics.mass_matrix")):
            A = np.asarray(out[idx])
            with np.errstate(all="ignore"):
                # det / (|row 1| |row 2|), without products that could overflow
                r1, r2 = np.hypot(A[0], A[2]), np.hypot(A[1], A[3])
                sine = (A[0] / r1) * (A[3] / r2) - (A[2] / r1) * (A[1] / r2)
            who = f"agent {spec.agents[j].name}'s parameters"
            where = lambda i: ", ".join(f"{n} = {Qj[a, i]:.3g}"          # noqa: E731
                                        for a, n in enumerate(names))
            hint = ("give dynamics whose M and B are invertible for every configuration "
                    "(`chainsym check` shows min |det B~| and |det M~|), or simulate with "
                    "--law kinematic, which does not use them")
            finite = np.all(np.isfinite(A), axis=0)
            if not finite.all():
                i = int(np.argmin(finite))
                raise SpecError(path, f"{label} is not finite at {where(i)} with {who}; the "
                                f"{L.law} law needs its inverse", hint)
            tiny = ~(np.abs(sine) > 1e-12)
            flip = np.flatnonzero(np.sign(sine) != np.sign(sine[0]))
            if tiny.any() or flip.size:
                i = int(np.argmax(tiny)) if tiny.any() else int(flip[0])
                what = (f"is singular at {where(i)}" if tiny.any() else
                        f"is singular somewhere in the state space: det {label} changes sign "
                        f"between {where(0)} and {where(i)}")
                raise SpecError(path, f"{label} {what} (with {who}); the {L.law} law "
                                f"divides by it", hint)


def stiffness_estimate(graph: CSRGraph, gamma: np.ndarray, delta: np.ndarray, decay: float,
                       floor: float, t_final: float, dt: float) -> Stiffness:
    """MATH.md section 9: in z the kinematic closed loop is z_j' = -(e_j + Delta_j) + phi~_j,
    whose slope at e = 0 is (gamma + delta) / sqrt(exp(-decay t) + floor), largest at t_final;
    times the coupling bound max_j (2 d_j + b_j)."""
    lam = max(graph.gershgorin_bound(), 1e-12)
    smooth = math.exp(-decay * t_final) + floor
    slope = float(np.max(gamma + delta)) / math.sqrt(smooth) if smooth > 0 else math.inf
    rate = lam * (1.0 + slope)
    dt_rate = dt * rate
    suggested_dt = 2.0 / rate if rate > 0 else dt
    denom = 2.0 / (dt * lam) - 1.0
    floor_needed = (float(np.max(gamma + delta)) / denom) ** 2 if denom > 0 else None
    return Stiffness(rate, dt_rate, suggested_dt, floor_needed, dt_rate <= 2.5)


def _summary(spec: Spec, law: str, data: dict, steps_done: int, wall: float, complete: bool,
             reason: str | None, artifact: Artifact, delta: np.ndarray, extra: dict) -> dict:
    ex = np.linalg.norm(data["x"] - data["xd"][:, None, :], axis=2)      # N x m
    ez = np.linalg.norm(data["z"] - data["xd"][:, None, :], axis=2)
    inputs = data["tau"] if "tau" in data else data["eta"]
    peak_in = np.max(np.abs(inputs), axis=(0, 2)) if inputs.shape[0] else np.zeros(spec.m)
    agents = []
    for j, a in enumerate(spec.agents):
        agents.append({
            "name": a.name,
            "final_x_error": float(ex[-1, j]) if ex.shape[0] else None,
            "peak_x_error": float(np.max(ex[:, j])) if ex.shape[0] else None,
            "final_z_error": float(ez[-1, j]) if ez.shape[0] else None,
            "peak_z_error": float(np.max(ez[:, j])) if ez.shape[0] else None,
            "peak_input": float(peak_in[j]),
        })
    out = {
        "spec_name": spec.name,
        "spec_hash": spec.hash,
        "law": law,
        "form": spec.form,
        "n": spec.n,
        "m": spec.m,
        "dt": spec.simulation.dt,
        "t_final": spec.simulation.t_final,
        "t_reached": float(data["t"][-1]) if data["t"].size else 0.0,
        "steps": steps_done,
        "record_every": spec.simulation.record_every,
        "wall_time_s": wall,
        "complete": complete,
        "reason": reason,
        "backend": artifact.backend,
        "artifact": str(artifact.path),
        "delta": [float(v) for v in delta],
        "max_final_x_error": float(np.max(ex[-1])) if ex.shape[0] and spec.m else None,
        "max_final_z_error": float(np.max(ez[-1])) if ez.shape[0] and spec.m else None,
        "agents": agents,
    }
    out.update(extra)
    return out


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
    require_law(spec.form, law, "law")
    sim = spec.simulation
    dt, steps, rec = sim.dt, sim.steps, sim.record_every
    artifact = artifact or generate(spec, backend=backend)
    L = artifact.manifest.layout(law)
    n, m = spec.n, spec.m
    graph = build_csr(spec.graph, m)
    C = constants(spec, L)
    man = artifact.manifest
    fns = load_functions(artifact, ["matrices", man.stage_functions(law)["gam"],
                                    man.stage_functions("kinematic")["mid"]])
    check_invertible(artifact, spec, L, C, fns)
    glob = globals_vector(spec, L)
    _stop_early(latch, "while the run was set up")
    if spec.controller.delta is not None:
        delta = np.array(spec.controller.delta, dtype=float)
    else:
        delta = leader_velocity_bound(artifact, law, L, spec, steps, dt, glob, latch)
    glob[L.slot("globals", "delta")] = delta
    S = initial_state(spec, L)
    sd = np.array(spec.leader.init, dtype=float)
    eng = make_engine(artifact, law, L, graph, C, glob, dt, threads=threads)
    out = np.zeros((m, L.nout))
    xd_out = np.zeros(2 * n)
    xd_max = np.zeros(n)
    warnings: list[str] = []

    # gamma at the initial state, for the stiffness estimate
    gam_f = fns[artifact.manifest.stage_functions(law)["gam"]]
    zeros = np.zeros((n, m))
    gam0 = np.asarray(gam_f.map(m)(*abi.stage_args(
        s=S.T, e=zeros, ed=zeros, t=np.zeros((1, m)), c=C.T,
        g=np.tile(glob[:, None], (1, m))))) if m else np.zeros((n, 1))
    stiff = stiffness_estimate(graph, np.max(gam0, axis=1), delta, spec.controller.decay,
                               spec.controller.floor, sim.t_final, dt)
    if not stiff.ok:
        warnings.append(stiff.message(dt))

    res = eng.run(0, 0, S, sd, out, xd_out, xd_max)
    if spec.simulation.initial_velocity == "matched" and L.dynamic:
        S[:, L.slot("state", "u")] = out[:, L.slot("out", "u_cmd")]
        res = eng.run(0, 0, S, sd, out, xd_out, xd_max)
    if res.status == OK and m:
        turn = _beta_rate(artifact, fns, spec, L, graph, S, C, glob, out, xd_out)
        if turn * dt > 0.5:
            warnings.append(f"stiffness: beta' reaches {turn:.3g} rad/s at t = 0, "
                            f"{turn * dt:.2g} rad per step; try --dt {0.2 / turn:.2g} or a "
                            "larger eps (G^-1 grows like 1/eps^2)")
    samples = list(range(0, steps + 1, rec))
    if samples[-1] != steps:
        samples.append(steps)
    N = len(samples)
    form_a = isinstance(spec.model, FormA)
    shapes = {"t": (N,), "xd": (N, n), "xd_dot": (N, n)}
    if form_a:
        shapes["qd"] = (N, L.nq)
    recorded = [(name, part, L.slot(part, entry)) for name, part, entry in L.recorded()]
    shapes.update({name: (N, m, sl.stop - sl.start) for name, _, sl in recorded})
    try:
        data = {k: np.zeros(s) for k, s in shapes.items()}
    except MemoryError:
        need = sum(math.prod(s) for s in shapes.values()) * 8
        raise SimulationError(f"cannot allocate the recorded data ({need / 1024 ** 3:.3g} GiB "
                              f"for {N} samples of {m} agents)", "raise --record-every or "
                              "simulation.record_every, or lower --t-final") from None

    source = {"out": out, "state": S, "consts": C}

    def record(k: int, step: int) -> None:
        data["t"][k] = step * dt
        data["xd"][k] = xd_out[:n]
        data["xd_dot"][k] = xd_out[n:]
        if form_a:
            data["qd"][k] = sd
        for name, part, sl in recorded:
            data[name][k] = source[part][:, sl]

    if res.status != OK:
        raise SimulationError("the initial state gives a non-finite control",
                              "check the initial states and eps")
    record(0, 0)
    done_k, steps_done, reason = 0, 0, None
    step = 0                  # the step the state S (and out, xd_out) is at
    complete = True
    bar = _progress(steps, quiet, progress_stream)
    # Python is entered between engine calls only: one call per recorded sample, a long
    # gap between samples cut into calls of about CALL_SECONDS each (see _Pacer)
    pace = _Pacer(20_000 // max(1, m))
    t0 = time.perf_counter()
    try:
        for k in range(1, N):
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
            if res.status != OK:
                who = spec.agents[res.bad_agent].name if 0 <= res.bad_agent < m else "leader"
                tbad = (res.bad_step if res.bad_step >= 0 else step) * dt
                what = "non-finite state" if res.status == NONFINITE else "evaluation failure"
                reason = f"{what} at t = {tbad:.6g} s in agent {who}"
                complete = False
                break
            if step < target:                     # a signal: stop at the step reached
                signame = latch.take()
                reason = f"interrupted by {signame} at t = {step * dt:.6g} s"
                complete = False
                if step > samples[done_k]:        # out, xd_out hold the outputs at `step`
                    record(k, step)
                    done_k, steps_done = k, step
                break
            record(k, target)
            done_k, steps_done = k, target
    finally:
        wall = time.perf_counter() - t0
        if bar is not None:
            bar.close()
    if not complete:
        data = {k: v[:done_k + 1] for k, v in data.items()}
    try:
        summary = _summary(spec, law, data, steps_done, wall, complete, reason, artifact,
                           delta, {"stiffness": {"dt_rate": stiff.dt_rate, "rate": stiff.rate,
                                                 "ok": stiff.ok}, "warnings": warnings,
                                   "threads": int(threads),
                                   "flags": list(artifact.manifest.flags)})
    except MemoryError:
        raise SimulationError(f"not enough memory to summarise {data['t'].size} samples of "
                              f"{m} agents", "raise --record-every or simulation.record_every, "
                              "or lower --t-final") from None
    return SimulationResult(data, summary, complete, reason, stiff, artifact, warnings)


def _stop_early(latch: SignalLatch, when: str) -> None:
    """Raise Interruption for a signal recorded before anything was recorded."""
    if latch.pending:
        name = latch.take()
        raise Interruption(name, f"interrupted by {name} {when}; nothing was written")


def _beta_rate(artifact, fns, spec, L, graph, S, C, glob, out, xd_out) -> float:
    """max |beta'| over the agents at t = 0, from the kinematic law (MATH.md section 9: G^-1
    scales like 1/eps^2, so small eps or large initial errors make beta spin fast)."""
    n, m = spec.n, spec.m
    Lk = artifact.manifest.layout("kinematic")
    Sk = np.zeros((m, Lk.ns))
    for name in Lk.names("state"):
        Sk[:, Lk.slot("state", name)] = S[:, L.slot("state", name)]
    Ck = np.zeros((m, Lk.nc))
    for name in Lk.names("consts"):
        Ck[:, Lk.slot("consts", name)] = C[:, L.slot("consts", name)]
    E = graph.exchange(out[:, L.slot("out", "z")], xd_out[:n])
    mid = fns[artifact.manifest.stage_functions("kinematic")["mid"]].map(m)
    sdot = np.asarray(mid(*abi.stage_args(s=Sk.T, e=E.T, ed=np.zeros((n, m)),
                                          t=np.zeros((1, m)), c=Ck.T,
                                          g=np.tile(glob[:, None], (1, m)))))
    rate = np.abs(sdot[Lk.slot("state", "beta")])
    return float(np.max(rate)) if rate.size and np.all(np.isfinite(rate)) else float("inf")


def _progress(total: int, quiet: bool, stream):
    stream = stream or sys.stderr
    if quiet or not getattr(stream, "isatty", lambda: False)():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, unit="step", file=stream, dynamic_ncols=True, leave=False)
