"""``chainsym simulate``: the run's flags, the run, its results folder and what it says.

The exit status follows the run's StopReason: 0 complete, 3 a failure (non-finite state,
evaluation failure, an agent outside model.domain, with advice built from the runtime's
figures), 130/143 a signal.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from ..errors import SimulationError, SpecError
from ..model.vocabulary import require_law
from ..runtime.outcome import stop_hint
from .build import build_artifact
from .common import load, table


def _overrides(spec, args):
    """The spec with --t-final, --dt and --record-every applied, held to the spec's own
    limits (steps, recorded memory): a SpecError names the flag."""
    from ..model.limits import override_run
    return override_run(spec, args.t_final, args.dt, args.record_every,
                        names={"t_final": "--t-final", "dt": "--dt",
                               "record_every": "--record-every"})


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
    """``chainsym simulate``: run the spec under the flags, write its results folder (the
    signals of the run's end held until it is in place) and print how the run went."""
    from ..pipeline import simulate
    from ..report.results import check_destination
    from ..runtime.signals import SignalLatch
    threads = _threads(args.threads)    # a flag's error before the spec is read
    spec, law = _spec_and_law(args)
    out_dir = Path(args.out) if args.out else Path("results") / spec.name / law
    check_destination(out_dir)          # refused before the run, not after it
    art = build_artifact(spec, args.backend, fast_math=args.fast_math)
    if not args.quiet:
        _print_plan(spec, law, art)
    # SIGINT and SIGTERM are acted on between engine calls during the run, and held from
    # its end until the results are in place (then: exit 130/143, the results kept)
    with SignalLatch() as latch:
        res = simulate(spec, law, threads=threads, artifact=art, check_dt=args.check_dt,
                       allow_incomplete=True, progress=not args.quiet, warn=False)
        for text in res.summary.warnings:      # the checks' advice, then the run's own
            print(f"warning: {text}", file=sys.stderr)
        res.save(out_dir, plots=not args.no_plots, options=_options(args, law))
        late = latch.take()
    if not args.quiet:
        _print_figures(res, spec, law)
    return _finish(res, spec, law, out_dir, late)


def _spec_and_law(args):
    """(spec, law) of the flags: the spec read with --t-final, --dt and --record-every
    (held to its limits) and the law checked against its form."""
    spec = load(args.spec, {"simulation.t_final": ("--t-final", args.t_final),
                            "simulation.dt": ("--dt", args.dt),
                            "simulation.record_every": ("--record-every", args.record_every)})
    law = args.law or spec.controller.law
    require_law(spec.form, law, "--law", getattr(spec.model, "dynamics_given", True))
    return _overrides(spec, args), law


def _options(args, law: str) -> dict:
    """The flags recorded as summary.json's ``options``."""
    return {"law": law, "t_final": args.t_final, "dt": args.dt,
            "record_every": args.record_every, "backend": args.backend,
            "threads": args.threads, "fast_math": bool(args.fast_math),
            "no_plots": bool(args.no_plots), "check_dt": bool(args.check_dt)}


def _print_plan(spec, law: str, art) -> None:
    """What is about to run: the team, the steps, the artifact and the network's figures."""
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


def _print_figures(res, spec, law: str) -> None:
    """The run's figures: the per-agent table, the dt check and the messages lost."""
    s = res.summary
    _print_agents(s.agents, law=law, data=res.data, offsets=spec.has_offsets)
    chk = s.dt_check
    if chk is not None:
        print(_dt_check_line(chk))
    if s.lost_fraction is not None:
        print(f"network: {s.messages_lost:,} of {s.messages:,} messages lost "
              f"({100 * s.lost_fraction:.3g} %)")


def _dt_check_line(chk: dict) -> str:
    """The line of --check-dt: the step error estimate, where it is worst and what one ulp
    of the initial state does."""
    if chk.get("max_error_estimate") is None:
        return f"dt check: {chk.get('note', 'not checked')}"
    rnd = chk.get("rounding") or {}
    return (f"dt check: step error estimate {chk['max_error_estimate']:.3g} (agent "
            f"{chk['agent_worst']} at t = {chk['t_worst']:.6g} s; from a run at "
            f"dt/2)" + (f"; one ulp moves the run by {rnd['max_change']:.3g}"
                        f"{' (rounding-sensitive)' if rnd.get('sensitive') else ''}"
                        if rnd else ""))


def _finish(res, spec, law: str, out_dir: Path, late: str | None) -> int:
    """The run's last line, then its exit: 0, or the error of a run that did not complete
    or of a signal that came in at its end (the results saved first)."""
    from ..errors import Interruption
    s = res.summary
    last = " (the last finite state)" if res.stop.kind.failure else ""
    print(f"{'complete' if res.complete else 'INCOMPLETE'}: t = {s.t_reached:g} s{last}, "
          f"{s.steps} steps in {s.wall_time_s:.2f} s; results in {out_dir}")
    if not res.complete:
        message = (f"simulation stopped: {res.stop.text}; partial results saved in {out_dir} "
                   "(summary.json says complete: false)")
        if res.stop.kind.signal:
            raise Interruption(res.stop.kind.value, message)
        noise = getattr(spec.network, "noise", None)
        raise SimulationError(message, stop_hint(res.stop, res.advice, law,
                                                 spec.simulation.dt, res.suggested_dt,
                                                 noise=noise))
    if late:
        # the signal came in the run's last engine call or while its results were written
        raise Interruption(late, f"{late} arrived at the end of the run; the complete "
                           f"results were saved in {out_dir} first")
    return 0


def _print_agents(agents, shown: int = 20, law: str = "kinematic", data=None,
                  offsets: bool = False) -> None:
    """The per-agent table: chained errors (with the formation offsets c when the team has
    them), physical errors in m and rad where the spec declares model.position / heading,
    and the peak inputs in their own columns: the chained command |eta| (kinematic law), or
    the velocities |u| and the actuator inputs |tau| (dynamic laws)."""
    import numpy as np

    from ..model.team import LARGE_TEAM
    c = " - c" if offsets else ""
    first = agents[0] if len(agents) else None
    physical = [(key, head) for key, head in
                (("final_position_error", "final position err [m]"),
                 ("final_heading_error", "final heading err [rad]"))
                if first is not None and getattr(first, key) is not None]
    peak_u = None
    if law != "kinematic" and data is not None and "u" in data and np.asarray(data["u"]).size:
        peak_u = np.abs(np.asarray(data["u"])).max(axis=(0, 2))
    header = ["agent", f"final |x - x_d{c}|", f"final |z - x_d{c}|",
              *[h for _, h in physical]]
    header += ["peak |eta|"] if law == "kinematic" else \
        (["peak |u|"] if peak_u is not None else []) + ["peak |tau|"]
    rows = []
    for j, a in enumerate(agents[:shown]):
        row = [a.name, _num(a.final_x_error), _num(a.final_z_error),
               *[_num(getattr(a, key)) for key, _ in physical]]
        if peak_u is not None:
            row.append(f"{float(peak_u[j]):.3g}")
        row.append(f"{a.peak_input:.3g}")
        rows.append(row)
    if rows:
        print(table(rows, header))
    if len(agents) > shown:
        where = "agents.npz" if len(agents) > LARGE_TEAM else "summary.json"
        print(f"... {len(agents) - shown} more agents in {where}")


def _num(v) -> str:
    return "-" if v is None else f"{v:.3e}"


def divergence_hint(advice, law: str, dt: float) -> str:
    """What to try after a failure (runtime.outcome.divergence_hint)."""
    from ..runtime.outcome import divergence_hint as hint
    return hint(advice, law, dt)


def cmd_animate(args) -> int:
    """Write the animation of a results folder (GIF through Pillow, MP4 through ffmpeg)."""
    from ..report.animate import animate
    out, kind, frames = animate(args.results, args.out, fps=args.fps, trail=args.trail,
                                frames=args.frames, size=tuple(args.size))
    what = "GIF written with Pillow" if kind == "pillow" else "MP4 written with ffmpeg"
    print(f"wrote {out}: {frames} frames at {args.fps} fps ({what})")
    return 0
