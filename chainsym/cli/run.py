"""``chainsym simulate``: the run's flags, the run, its results folder and what it says.

The exit status follows the run's StopReason: 0 complete, 3 a failure (non-finite state,
evaluation failure, an agent outside model.domain, with advice built from the runtime's
figures), 130/143 a signal.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from ..errors import SimulationError, SpecError
from ..model.team import LARGE_TEAM
from ..model.vocabulary import require_law
from ..runtime.outcome import StopKind
from .build import build_artifact
from .common import load, table


def _overrides(spec, args):
    """The spec with --t-final, --dt and --record-every applied, held to the spec's own
    limits (steps, recorded memory): a SpecError names the flag."""
    from ..model.limits import check_run_size, dividing_step, step_remainder
    flags = {"t_final": "--t-final", "dt": "--dt", "record_every": "--record-every"}
    changes = {}
    for key in ("t_final", "dt"):
        val = getattr(args, key)
        if val is not None:
            if not math.isfinite(val) or val <= 0:
                raise SpecError(flags[key], f"must be a positive number, got {val}",
                                "give e.g. --dt 1e-3" if key == "dt" else
                                "give e.g. --t-final 20")
            changes[key] = val
    if args.record_every is not None:
        if args.record_every < 1:
            raise SpecError("--record-every", "must be a whole number >= 1", "give e.g. 10")
        changes["record_every"] = args.record_every
    if not changes:
        return spec
    sim = spec.simulation
    t_final = changes.get("t_final", sim.t_final)
    dt = changes.get("dt", sim.dt)
    record_every = changes.get("record_every", sim.record_every)
    steps_flag = flags["t_final"] if "t_final" in changes else flags["dt"]
    end = step_remainder(t_final, dt)
    if end is not None:
        flag = "--dt" if "dt" in changes else "--t-final"
        raise SpecError(flag, f"dt = {dt:g} s does not divide t_final = {t_final:g} s (a "
                        f"whole number of steps ends at t = {end:.6g} s)",
                        f"give --dt {dividing_step(t_final, dt):.6g}, which divides it"
                        if flag == "--dt" else f"give a --t-final that is a multiple of "
                        f"dt = {dt:g}, e.g. {max(1, round(t_final / dt)) * dt:g}")
    if dt > t_final:
        raise SpecError("--dt" if "dt" in changes else "--t-final",
                        "the step is longer than the run", "give a smaller --dt")
    check_run_size(t_final, dt, record_every, spec.model, spec.m,
                   paths={"steps": steps_flag,
                          "record_every": flags["record_every"] if "record_every" in changes
                          else steps_flag})
    return spec.with_simulation(**changes)


def _threads(text: str) -> int:
    from ..runtime.simulate import THREADS_PER_CORE, max_threads
    if text == "auto":
        return max(1, len(os.sched_getaffinity(0)))
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise SpecError("--threads", f"must be a whole number >= 1 or auto, got '{text}'",
                        "give e.g. --threads 2 or --threads auto")
    if n > max_threads():
        raise SpecError("--threads", f"at most {max_threads()} (the usable cores times "
                        f"{THREADS_PER_CORE}), got {n}", "give --threads auto for one thread "
                        "per usable core")
    return n


def cmd_simulate(args) -> int:
    from ..errors import Interruption
    from ..report.results import check_destination, write_results
    from ..runtime.signals import SignalLatch
    from ..runtime.simulate import simulate
    spec = load(args.spec)
    law = args.law or spec.controller.law
    require_law(spec.form, law, "--law", getattr(spec.model, "dynamics_given", True))
    spec = _overrides(spec, args)
    threads = _threads(args.threads)
    out_dir = Path(args.out) if args.out else Path("results") / spec.name / law
    check_destination(out_dir)          # refused before the run, not after it
    art = build_artifact(spec, args.backend, fast_math=args.fast_math)
    if not args.quiet:
        print(f"{spec.name}: {law} law, {spec.m} agents, n = {spec.n}, "
              f"{spec.simulation.steps} steps of {spec.simulation.dt:g} s, backend "
              f"{art.backend} ({'cache hit' if art.hit else 'built'}: {art.path})")
        net = spec.network
        if net is not None and net.exchanges:
            from ..runtime.network import memory_bytes
            print(f"network: delay {net.delay_steps(spec.simulation.dt)} steps (history "
                  f"{memory_bytes(spec, law) / 2 ** 20:.3g} MiB), loss {net.loss or 0:g}, "
                  f"noise {net.noise or 0:g}, seed {net.seed}, "
                  f"{len(net.schedule)} switch(es)")
    # SIGINT and SIGTERM are acted on between engine calls during the run, and held from
    # its end until the results are in place (then: exit 130/143, the results kept)
    with SignalLatch() as latch:
        res = simulate(spec, law, artifact=art, threads=threads, quiet=args.quiet)
        for advice in res.advice:
            print(f"warning: {advice.text}", file=sys.stderr)
        for text in res.summary.warnings[len(res.advice):]:   # found by the run itself
            print(f"warning: {text}", file=sys.stderr)
        plots = None
        if not args.no_plots and res.data["t"].size > 1:
            from ..report.plots import plot_context, write_plots
            names = spec.agents.names
            params = res.summary.inertia_parameters
            ctx = plot_context(spec, law)
            plots = lambda d: write_plots(res.data, params, d, names, law,  # noqa: E731
                                          spec.form, ctx)
        doc = res.summary.to_dict()
        doc["options"] = {"law": law, "t_final": args.t_final, "dt": args.dt,
                          "record_every": args.record_every, "backend": args.backend,
                          "threads": args.threads, "fast_math": bool(args.fast_math),
                          "no_plots": bool(args.no_plots)}
        write_results(out_dir, res.data, doc, plots, agents=res.summary.agent_arrays())
        late = latch.take()
    s = res.summary
    if not args.quiet:
        _print_agents(s.agents)
        if s.lost_fraction is not None:
            print(f"network: {s.messages_lost:,} of {s.messages:,} messages lost "
                  f"({100 * s.lost_fraction:.3g} %)")
    print(f"{'complete' if res.complete else 'INCOMPLETE'}: t = {s.t_reached:g} s, "
          f"{s.steps} steps in {s.wall_time_s:.2f} s; results in {out_dir}")
    if not res.complete:
        message = (f"simulation stopped: {res.stop.text}; partial results saved in {out_dir} "
                   "(summary.json says complete: false)")
        if res.stop.kind.signal:
            raise Interruption(res.stop.kind.value, message)
        if res.stop.kind is StopKind.OUTSIDE:
            raise SimulationError(message, "the model holds inside model.domain only: start "
                                  "the agents nearer the leader, keep the leader inside the "
                                  "domain, or use gains and eps that keep the transient "
                                  "smaller")
        raise SimulationError(message, divergence_hint(res.advice, law, spec.simulation.dt))
    if late:
        # the signal came in the run's last engine call or while its results were written
        raise Interruption(late, f"{late} arrived at the end of the run; the complete "
                           f"results were saved in {out_dir} first")
    return 0


def _print_agents(agents, shown: int = 20) -> None:
    rows = [[a.name, f"{a.final_x_error:.3e}", f"{a.final_z_error:.3e}",
             f"{a.peak_input:.3g}"] for a in agents[:shown]]
    if rows:
        print(table(rows, ["agent", "final |x - x_d|", "final |z - x_d|", "peak |input|"]))
    if len(agents) > shown:
        where = "agents.npz" if len(agents) > LARGE_TEAM else "summary.json"
        print(f"... {len(agents) - shown} more agents in {where}")


def divergence_hint(advice, law: str, dt: float) -> str:
    """What to try after a failure: the smallest step the advice suggests (as its warning
    showed it) when below dt, else a quarter of dt; more smoothing; and for the dynamic laws
    an invertible B~ and M~."""
    suggested = [a.shown_dt for a in advice if 0 < a.shown_dt < dt]
    if suggested:
        text = f"try --dt {min(suggested):.6g} (the stiffness estimate)"
    else:
        text = f"try a smaller --dt (e.g. {dt / 4:.6g})"
    text += " or a larger controller.smoothing.floor"
    if law != "kinematic":
        text += (f"; the {law} law also needs B~ and M~ to stay invertible along the path "
                 "(`chainsym check SPEC` shows min |det B~| and |det M~|)")
    return text



def cmd_animate(args) -> int:
    """Write the animation of a results folder (GIF through Pillow, MP4 through ffmpeg)."""
    from ..report.animate import animate
    out, kind, frames = animate(args.results, args.out, fps=args.fps, trail=args.trail,
                                frames=args.frames, size=tuple(args.size))
    what = "GIF written with Pillow" if kind == "pillow" else "MP4 written with ffmpeg"
    print(f"wrote {out}: {frames} frames at {args.fps} fps ({what})")
    return 0
