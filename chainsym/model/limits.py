"""How large a run may be: the step count and the memory of its recorded data.

One check for the spec loader, ``Spec.with_simulation`` and the command-line overrides.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Mapping

from ..errors import SpecError
if TYPE_CHECKING:
    from .spec import Model

MAX_STEPS = 2_000_000_000
MAX_RECORD_BYTES = 8 * 1024 ** 3

#: peak memory of a run per byte of recorded data: the recorded arrays themselves plus the
#: temporaries of the summary's error norms (measured peak RSS over the recorded arrays'
#: size: 1.73 for the kinematic law, 1.52-1.75 for the others, paper spec at 5 and 200 agents)
RECORD_OVERHEAD = 1.8
#: plots draw at most this many agents ...
PLOTTED_AGENTS = 50
#: ... and take about this many bytes per recorded sample of each agent drawn (matplotlib's
#: copies while a figure is drawn; measured 300 at 5 and at 50 of 200 agents drawn)
PLOT_BYTES_PER_SAMPLE = 320


def recorded_doubles(model: Model) -> tuple[int, int]:
    """Numbers recorded per sample: (per agent, for the whole team), for the law that records
    the most (x, z, beta, eta; for form A also q, and u, tau, a^ of the dynamic laws)."""
    n = model.n
    per_agent = 3 * n
    team = 1 + 2 * n                                   # t, x_d, x_d'
    if model.is_form_a:
        nq = model.nq
        per_agent += nq + 4 + len(model.inertia_parameters)
        if model.input_limits or model.velocity_limits:   # tau_cmd, or u and u_cmd
            per_agent += 4
        team += nq
    return per_agent, team


def run_memory(steps: int, record_every: int, model: Model, m: int) -> float:
    """Bytes a run of ``steps`` steps recording every ``record_every``-th step needs at its
    peak (recorded arrays, the summary's temporaries and the plots), see RECORD_OVERHEAD."""
    per_agent, team = recorded_doubles(model)
    samples = steps // record_every + 2
    return samples * (RECORD_OVERHEAD * 8 * (m * per_agent + team)
                      + PLOT_BYTES_PER_SAMPLE * min(m, PLOTTED_AGENTS))


def check_run_size(t_final: float, dt: float, record_every: int, model: Model, m: int,
                   error=SpecError, paths: Mapping[str, str] | None = None) -> int:
    """The number of steps of a run, after refusing one with more than MAX_STEPS steps or
    whose recorded data would need more than MAX_RECORD_BYTES of memory. Used by the spec
    loader and by the command-line overrides: ``paths`` names what a refusal points at
    ("steps", "record_every"; by default the spec's fields), ``error(path, message, hint)``
    makes the SpecError."""
    paths = {"steps": "simulation.dt", "record_every": "simulation.record_every",
             **(paths or {})}
    ratio = t_final / dt if dt > 0 else math.inf
    if not math.isfinite(ratio) or ratio > MAX_STEPS + 0.5:
        raise error(paths["steps"], f"the run would take about {ratio:.3g} steps (more "
                    f"than {MAX_STEPS:.0e})", "raise simulation.dt (--dt) or lower t_final "
                    "(--t-final)")
    steps = round(ratio)
    size = run_memory(steps, record_every, model, m)
    if size > MAX_RECORD_BYTES:
        raise error(paths["record_every"], f"recording every {record_every} of {steps} "
                    f"steps for {m} agents would need about {size / 1024 ** 3:.3g} GiB of "
                    f"memory (more than {MAX_RECORD_BYTES / 1024 ** 3:g} GiB)",
                    "raise record_every (--record-every) or dt, lower t_final, or use "
                    "fewer agents")
    return steps


#: the most memory the network's history (the delay's ring buffer) may take
MAX_RING_BYTES = 8 * 1024 ** 3


def ring_buffer_bytes(delay_steps: int, n: int, m: int, dynamic: bool) -> int:
    """Bytes of the delay's history (docs/math.md, section 13): D + 1 steps of every agent's
    four RK4 stages, 8 (D+1) 4 n m bytes for the kinematic law (z), twice that for the
    dynamic laws (z and z'), plus the leader's 8 (D+1) 8 n (x_d and x_d' at four stages)."""
    slots = 8 * (delay_steps + 1)
    return slots * 4 * n * m * (2 if dynamic else 1) + slots * 8 * n


def step_remainder(t_final: float, dt: float) -> float | None:
    """None when the fixed step ``dt`` divides ``t_final`` (within 1e-9 of a step), else
    where the nearest whole number of steps would end the run instead of t_final."""
    steps = max(1, round(t_final / dt))
    end = steps * dt
    if abs(end - t_final) <= 1e-9 * dt + 1e-12 * t_final:
        return None
    return end


def dividing_step(t_final: float, dt: float) -> float:
    """The largest step <= ``dt`` that divides ``t_final`` (t_final / ceil(t_final / dt))."""
    return t_final / math.ceil(t_final / dt - 1e-9)


def nice_step(t_final: float, dt_max: float) -> float:
    """A step <= ``dt_max`` that divides ``t_final``: the largest of 1, 2, 2.5 and 5 times a
    power of ten that does (within six decades below dt_max), else t_final / ceil(t_final /
    dt_max)."""
    if not (dt_max > 0 and math.isfinite(dt_max)) or not t_final > 0:
        return dt_max
    top = math.floor(math.log10(dt_max))
    for exp in range(top, top - 6, -1):
        for mant in (5.0, 2.5, 2.0, 1.0):
            v = float(f"{mant * 10.0 ** exp:.12g}")
            if v <= dt_max and step_remainder(t_final, v) is None:
                return v
    return dividing_step(t_final, dt_max)



def override_run(spec, t_final: float | None = None, dt: float | None = None,
                 record_every: int | None = None, names: Mapping[str, str] | None = None):
    """``spec`` with the run's t_final, dt and record_every changed (None: kept), held to
    the spec's own limits (a divisor step, steps, recorded memory). ``names`` says how the
    caller names each setting in a SpecError (the CLI: --t-final, --dt, --record-every;
    the API: its keywords); a fix naming a step proposes one that divides t_final."""
    names = {"t_final": "t_final", "dt": "dt", "record_every": "record_every",
             **(names or {})}
    flag = names.get

    def give(key: str, value: str) -> str:      # --dt 0.001 (a flag) or dt=0.001 (keyword)
        name = flag(key)
        return f"{name} {value}" if name.startswith("-") else f"{name}={value}"
    changes = {}
    for key, val in (("t_final", t_final), ("dt", dt)):
        if val is not None:
            if isinstance(val, bool) or not isinstance(val, (int, float)) \
                    or not math.isfinite(val) or val <= 0:
                raise SpecError(flag(key), f"must be a positive number, got {val!r}",
                                f"give e.g. {give(key, '1e-3')}" if key == "dt" else
                                f"give e.g. {give(key, '20')}")
            changes[key] = float(val)
    if record_every is not None:
        if isinstance(record_every, bool) or not isinstance(record_every, int) \
                or record_every < 1:
            raise SpecError(flag("record_every"), "must be a whole number >= 1",
                            "give e.g. 10")
        changes["record_every"] = record_every
    if not changes:
        return spec
    sim = spec.simulation
    t_final = changes.get("t_final", sim.t_final)
    dt = changes.get("dt", sim.dt)
    record_every = changes.get("record_every", sim.record_every)
    steps_flag = flag("t_final") if "t_final" in changes else flag("dt")
    end = step_remainder(t_final, dt)
    if end is not None:
        which = "dt" if "dt" in changes else "t_final"
        raise SpecError(flag(which), f"dt = {dt:g} s does not divide t_final = {t_final:g} s "
                        f"(a whole number of steps ends at t = {end:.6g} s)",
                        f"give {give('dt', f'{nice_step(t_final, dt):.6g}')}, which divides it"
                        if which == "dt" else f"give a {flag('t_final')} that is a multiple "
                        f"of dt = {dt:g}, e.g. {max(1, round(t_final / dt)) * dt:g}")
    if dt > t_final:
        raise SpecError(flag("dt") if "dt" in changes else flag("t_final"),
                        "the step is longer than the run", f"give a smaller {flag('dt')}")
    check_run_size(t_final, dt, record_every, spec.model, spec.m,
                   paths={"steps": steps_flag,
                          "record_every": flag("record_every") if "record_every" in changes
                          else steps_flag})
    return spec.with_simulation(**changes)
