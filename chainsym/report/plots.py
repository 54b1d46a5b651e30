"""PNG plots of a results folder: chained states (the report's Figs. 3-11), paths, errors,
inputs and parameter estimates.

Figures are built with ``matplotlib.figure.Figure`` and drawn by ``FigureCanvasAgg``; pyplot
is never imported, so no global figure state is created or leaked. Each PNG is written to a
temporary name in the output folder and renamed into place.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Iterator, Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import OutputError
from ..fileio import replace_file
from .plot_context import PlotContext, plot_context  # noqa: F401  (re-exported)

MAX_AGENTS = 50          # agents drawn per figure; larger teams are sampled evenly
DPI = 110
_LEADER = dict(color="black", linestyle="--", linewidth=2.2, zorder=5)
_SWITCH = dict(color="0.45", linestyle="--", linewidth=0.7, zorder=1)
_NORM_CHUNK = 4_000_000  # elements per chunk when reducing over every agent


_GREEK = {"alpha", "beta", "gamma", "delta", "epsilon", "zeta", "eta", "theta", "iota",
          "kappa", "lambda", "mu", "nu", "xi", "pi", "rho", "sigma", "tau", "upsilon", "phi",
          "chi", "psi", "omega", "Gamma", "Delta", "Theta", "Lambda", "Xi", "Pi", "Sigma",
          "Upsilon", "Phi", "Psi", "Omega"}
_NAME_RE = re.compile(r"([A-Za-z]+?)_?([0-9]+|(?<=_)[A-Za-z0-9]+)?")


def tex(name: str) -> str:
    """A spec name as mathtext: ``tau1`` -> $\\tau_{1}$, ``theta_d`` -> $\\theta_{d}$,
    ``X`` -> $X$; a name that is not of that shape is shown as it is (escaped)."""
    m = _NAME_RE.fullmatch(str(name))
    if m is None:
        return _label(name)
    base, sub = m.group(1), m.group(2)
    if base.lower().endswith("_"):
        return _label(name)
    head = "\\" + base if base in _GREEK else (base if len(base) == 1 else
                                               r"\mathrm{" + base + "}")
    return f"${head}_{{{tex_sub(sub)}}}$" if sub else f"${head}$"


def tex_sub(sub: str) -> str:
    return "\\" + sub if sub in _GREEK else (sub if len(sub) == 1 or sub.isdigit() else
                                             r"\mathrm{" + sub + "}")


def _axis_name(name: str, units: Mapping[str, str]) -> str:
    unit = units.get(name)
    return f"{tex(name)} [{unit}]" if unit else tex(name)


def select_agents(m: int, limit: int = MAX_AGENTS) -> np.ndarray:
    """Indices of at most ``limit`` agents, evenly spread over 0..m-1 (first and last kept)."""
    if m <= limit:
        return np.arange(m)
    return np.unique(np.linspace(0, m - 1, limit).round().astype(int))


def _form(form: str) -> str:
    f = str(form).strip().upper()
    f = f[4:].strip(" _-") if f.startswith("FORM") else f
    if f not in ("A", "B"):
        raise OutputError(f"unknown model form '{form}' for plots", hint="use 'A' or 'B'")
    return f


def _require(data: Mapping[str, np.ndarray], key: str, ndim: int) -> np.ndarray:
    if key not in data:
        raise OutputError(f"results data has no array '{key}'",
                          hint="re-run `chainsym simulate`; the trajectory file is incomplete")
    arr = np.asarray(data[key])
    if arr.ndim != ndim:
        raise OutputError(f"results array '{key}' has shape {arr.shape}, expected {ndim} axes")
    return arr


def _label(name: str) -> str:
    # matplotlib hides labels starting with "_" and parses "$" as mathtext
    name = str(name).replace("$", r"\$")
    return " " + name if name.startswith("_") else name


class _Team:
    """The agents drawn in every figure and the wording that goes with them."""

    def __init__(self, m: int, agent_names: list[str], law: str):
        if len(agent_names) != m:
            raise OutputError(f"{len(agent_names)} agent names for {m} agents in the results",
                              hint="pass the spec's agent names in the spec's order")
        self.m = m
        self.idx = select_agents(m)
        self.names = [agent_names[i] for i in self.idx]
        self.sampled = len(self.idx) < m
        self.law = law

    def pick(self, a) -> np.ndarray:
        """The drawn agents' part of an (N, m, ...) array (a memory map too)."""
        return np.asarray(a[:, self.idx, ...])

    @property
    def who(self) -> str:
        if self.sampled:
            return f"{len(self.idx)} of {self.m} agents (evenly chosen)"
        return "every agent"

    def suffix(self) -> str:
        return f"({self.law} law)"

    def colors(self):
        import matplotlib
        cmap = matplotlib.colormaps["tab10" if len(self.idx) <= 10 else "viridis"]
        k = len(self.idx)
        if k <= 10:
            return [cmap(i) for i in range(k)]
        return [cmap(i / max(k - 1, 1)) for i in range(k)]

    def legend(self, ax, leader: bool = True) -> None:
        if len(self.idx) <= 10:
            ax.legend(fontsize=7, loc="best")
        elif leader:
            ax.legend(handles=[h for h, lab in zip(*ax.get_legend_handles_labels())
                               if lab == "leader"], fontsize=7, loc="best")


def _agent_lines(ax, team: _Team, t: np.ndarray, ys: np.ndarray) -> None:
    """ys: (N, k) for the selected agents."""
    for j, (c, name) in enumerate(zip(team.colors(), team.names)):
        ax.plot(t, ys[:, j], color=c, linewidth=0.8, alpha=0.85, label=_label(name))


def _mark_switches(ax, t: np.ndarray, switches: Sequence[float]) -> None:
    """Thin dashed vertical lines at the graph switches within the recorded times (the
    first one labelled for the legend)."""
    shown = [s for s in switches if t.size and t[0] <= s <= t[-1]]
    if shown:      # one collection, however many switches (a line each cost minutes)
        ax.vlines(shown, 0, 1, transform=ax.get_xaxis_transform(),
                  label="graph switch" if len(shown) == 1 else
                  f"graph switches ({len(shown):,})", colors=_SWITCH["color"],
                  linestyles=_SWITCH["linestyle"], linewidths=_SWITCH["linewidth"],
                  zorder=_SWITCH["zorder"])


def _norm_max_all(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """max_j ||a[:, j] - ref|| over every agent, in chunks (a may be huge or memory-mapped)."""
    N, m, n = a.shape
    step = max(1, _NORM_CHUNK // max(N * n, 1))
    out = np.full(N, -np.inf)
    for s in range(0, m, step):
        d = np.linalg.norm(np.asarray(a[:, s:s + step, :]) - ref[:, None, :], axis=2)
        out = np.fmax(out, np.max(d, axis=1))
    return out


def _log_safe(e: np.ndarray) -> np.ndarray:
    e = np.array(e, dtype=float)
    e[~(e > 0)] = np.nan   # zeros and negatives are not drawn on the log axis
    return e


def _new_figure(size=(8.0, 4.5), rows: int = 1):
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _panels(team, t, arr, ylabels, title, size, switches=()) -> Figure:
    """One panel per component of ``arr`` (N x m x k): every shown agent against time."""
    fig, axes = _new_figure(size, rows=arr.shape[2])
    for k, ax in enumerate(axes):
        _agent_lines(ax, team, t, arr[:, :, k])
        _mark_switches(ax, t, switches)
        ax.set_ylabel(ylabels[k])
        ax.grid(True, alpha=0.3)
    team.legend(axes[0], leader=False)
    axes[0].set_title(title)
    axes[-1].set_xlabel("$t$ [s]")
    return fig


def _decimation_note(beta: np.ndarray | None, ctx: PlotContext) -> str:
    """A note when the samples are too far apart for the transverse oscillation: beta
    moves by more than 0.5 rad between two samples."""
    if beta is None or beta.shape[0] < 2 or beta.shape[2] == 0:
        return ""
    jump = float(np.nanmax(np.abs(np.diff(beta, axis=0))))
    if not jump > 0.5:
        return ""
    every = f" (one sample every {ctx.record_every} steps)" if ctx.record_every > 1 else ""
    return (f"\ndecimated{every}: beta moves up to {jump:.2g} rad between samples;\n"
            "the fast oscillation is not resolved (lower record_every to draw it)")


def _zoom_inputs(axes, t: np.ndarray, inp: np.ndarray) -> str:
    """Clip the y-axes of the input panels to their values after the start-up transient
    (the first 5 % of the run) when the start-up peak is over 3x larger; returns a note."""
    if t.size < 20:
        return ""
    late = t >= t[0] + 0.05 * (t[-1] - t[0])
    notes = []
    for k, ax in enumerate(axes):
        vals = inp[late, :, k]
        peak = float(np.nanmax(np.abs(inp[:, :, k]))) if inp.size else 0.0
        if not vals.size or not np.isfinite(vals).any():
            continue
        lo, hi = float(np.nanmin(vals)), float(np.nanmax(vals))
        span = max(hi - lo, 1e-12)
        if peak > 3 * max(abs(lo), abs(hi), 1e-300):
            ax.set_ylim(lo - 0.1 * span, hi + 0.1 * span)
            notes.append(f"{peak:.3g}")
    if not notes:
        return ""
    return (f"\ny-axes show $t \\geq$ {t[0] + 0.05 * (t[-1] - t[0]):.3g} s; start-up peaks "
            "$|\\cdot|$ = " + ", ".join(notes) + " are off the scale")


def iter_figures(data: Mapping[str, np.ndarray], parameter_names: Sequence[str],
                 agent_names: list[str], law: str, form: str,
                 context: PlotContext | None = None) -> Iterator[tuple[str, Figure]]:
    """Yield (file name, figure) one at a time, so only one figure is alive while saving.

    ``context`` (``plot_context(spec, law)``) names the axes after the spec's variables,
    draws the agents' true parameters with the estimates and input limits with the inputs.

    ``parameter_names`` label the estimates of a_hat (Summary.inertia_parameters); without
    one name per estimate they are called a_1, a_2, ..."""
    form = _form(form)
    ctx = context or PlotContext()
    team = _checked_team(data, agent_names, law, form, ctx)
    xs = team.pick(_require(data, "x", 3))
    yield from _chained_figures(data, team, xs, ctx)
    yield "paths.png", _paths_figure(data, team, xs, form, ctx)
    yield "errors.png", _errors_figure(data, team, xs, form, ctx)
    del xs
    yield "inputs.png", _inputs_figure(data, team, ctx)
    if "a_hat" in data:
        yield "parameters.png", _parameters_figure(data, parameter_names, team, ctx)


def _input_key(data: Mapping[str, np.ndarray], law: str, ctx: PlotContext) -> tuple[str, str]:
    """(array, what it is) of the inputs figure: the chained command eta (kinematic law, or
    the velocities u the robots received under velocity limits) or the actuator inputs tau."""
    if law == "kinematic" and ctx.input_limits and "u" in data:
        return "u", "velocities $u$ the robots received"
    if law == "kinematic":
        return "eta", r"chained velocity command $\eta$"
    return "tau", r"actuator inputs $\tau$"


def _checked_team(data: Mapping[str, np.ndarray], agent_names: list[str], law: str,
                  form: str, ctx: PlotContext) -> _Team:
    """The team drawn, once every array is checked (so a bad file writes no plot at all)."""
    t = _require(data, "t", 1)
    x = _require(data, "x", 3)
    xd = _require(data, "xd", 2)
    z = _require(data, "z", 3)
    N, m, n = x.shape
    if N == 0:
        raise OutputError("results hold no recorded samples", hint="check simulation.t_final")
    if t.shape[0] != N or xd.shape != (N, n) or z.shape != x.shape:
        raise OutputError(f"inconsistent results arrays: t {t.shape}, x {x.shape}, "
                          f"xd {xd.shape}, z {z.shape}")
    team = _Team(m, agent_names, law)
    key, _ = _input_key(data, law, ctx)
    more = [(key, 3)] + ([("q", 3), ("qd", 2)] if form == "A" else [])
    more += [("a_hat", 3)] if "a_hat" in data else []
    for k, nd in more:
        arr = _require(data, k, nd)
        if arr.shape[0] != N or (nd == 3 and arr.shape[1] != m):
            raise OutputError(f"results array '{k}' has shape {arr.shape}; expected "
                              f"{N} samples" + (f" of {m} agents" if nd == 3 else ""))
    return team


def _chained_figures(data, team: _Team, xs: np.ndarray,
                     ctx: PlotContext) -> Iterator[tuple[str, Figure]]:
    """The chained states against time, one file per component, with the leader's."""
    t, xd = np.asarray(data["t"]), np.asarray(data["xd"])
    for i in range(xs.shape[2]):
        fig, (ax,) = _new_figure()
        _agent_lines(ax, team, t, xs[:, :, i])
        ax.plot(t, xd[:, i], label="leader", **_LEADER)
        _mark_switches(ax, t, ctx.switch_times)
        ax.set_title(f"chained state $x_{{{i + 1}}}$ of {team.who} and the leader's "
                     f"$x_{{d,{i + 1}}}$ {team.suffix()}")
        ax.set_xlabel("$t$ [s]")
        ax.set_ylabel(f"$x_{{{i + 1}}}$")
        ax.grid(True, alpha=0.3)
        team.legend(ax)
        yield f"chained_x{i + 1}.png", fig


def _path_points(data, team: _Team, xs: np.ndarray, form: str, ctx: PlotContext):
    """(agents' x and y, leader's x and y, what is drawn, x label, y label) of the paths:
    the position in the plane (form A: every step where the context holds a dense path)
    or (x1, x2) (form B)."""
    xd = np.asarray(data["xd"])
    if form != "A":
        return (xs[:, :, 0], xs[:, :, 1], xd[:, 0], xd[:, 1], "paths in $(x_1, x_2)$",
                "$x_1$", "$x_2$")
    q = _require(data, "q", 3)
    qd = _require(data, "qd", 2)
    i0, i1 = ctx.position
    names = list(ctx.configuration) or [f"q_{k + 1}" for k in range(q.shape[2])]
    qs = team.pick(q)
    px, py, lx, ly = qs[:, :, i0], qs[:, :, i1], qd[:, i0], qd[:, i1]
    dense = ctx.dense_path
    if dense is not None and dense[1].shape[1] == team.m and dense[1].shape[0] >= px.shape[0]:
        px, py = dense[1][:, team.idx, 0], dense[1][:, team.idx, 1]   # every step, not decimated
        lx, ly = dense[2][:, 0], dense[2][:, 1]
    return (px, py, lx, ly, "plane paths", _axis_name(names[i0], ctx.units),
            _axis_name(names[i1], ctx.units))


def _paths_figure(data, team: _Team, xs: np.ndarray, form: str, ctx: PlotContext) -> Figure:
    """The agents' and the leader's paths, with their starts marked."""
    fig, (ax,) = _new_figure((6.5, 6.0))
    px, py, lx, ly, what, xl, yl = _path_points(data, team, xs, form, ctx)
    for j, (c, name) in enumerate(zip(team.colors(), team.names)):
        ax.plot(px[:, j], py[:, j], color=c, linewidth=0.8, alpha=0.85, label=_label(name))
        ax.plot(px[0, j], py[0, j], "o", color=c, markersize=4)
    ax.plot(lx, ly, label="leader", **_LEADER)
    ax.plot(lx[0], ly[0], "s", color="black", markersize=5, zorder=6)
    dense = ctx.dense_path if form == "A" else None
    beta = np.asarray(data["beta"])[:, team.idx, :] if "beta" in data else None
    note = "" if dense is not None else _decimation_note(beta, ctx)
    ax.set_title(f"{what} of {team.who} and the leader {team.suffix()}\n"
                 "(circles: start of each agent; square: leader start)" + note, fontsize=9)
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    team.legend(ax)
    return fig


def _errors_figure(data, team: _Team, xs: np.ndarray, form: str, ctx: PlotContext) -> Figure:
    """The tracking errors ||x_j - x_d - c_j||, ||z_j - x_d - c_j|| on log axes (c_j the
    formation offsets: what the summary reports), then the physical errors in m and rad
    where the spec declares model.position / model.heading."""
    t, xd = np.asarray(data["t"]), np.asarray(data["xd"])
    m, n = team.m, xs.shape[2]
    c = ctx.offsets if ctx.offsets is not None and ctx.offsets.shape == (m, n) else None
    phys = {}
    if form == "A" and (ctx.declared_position is not None or ctx.declared_heading is not None):
        from ..runtime.summary import physical_errors
        phys = physical_errors(team.pick(_require(data, "q", 3)), _require(data, "qd", 2),
                               ctx.declared_position, ctx.declared_heading,
                               None if c is None else c[team.idx])
    fig, axes = _new_figure((8.0, 7.0 + 2.6 * len(phys)), rows=2 + len(phys))
    for ax, (kind, err) in zip(axes[2:], phys.items()):
        _physical_panel(ax, team, t, kind, err, c is not None, ctx)
    for ax, sym in ((axes[0], "x"), (axes[1], "z")):
        full = _require(data, sym, 3)
        _error_panel(ax, team, t, xd, xs if sym == "x" else team.pick(full), full, c, sym,
                     ctx.switch_times)
    axes[0].set_title(f"tracking errors of {team.who}, {team.law} law" +
                      (" ($c_j$: formation offsets)" if c is not None else ""))
    axes[-1].set_xlabel("$t$ [s]")
    return fig


def _physical_panel(ax, team: _Team, t: np.ndarray, kind: str, err: np.ndarray,
                    offsets: bool, ctx: PlotContext) -> None:
    """One physical error (position in m or heading in rad) on a linear axis from 0: they
    oscillate down to it."""
    _agent_lines(ax, team, t, err)
    _mark_switches(ax, t, ctx.switch_times)
    ax.set_ylim(bottom=0.0)
    hname = (ctx.configuration[ctx.declared_heading] if ctx.declared_heading is not None
             and ctx.declared_heading < len(ctx.configuration) else "heading")
    ax.set_ylabel(("position error" + (" (to its formation place)" if offsets
                                       else "") + " [m]") if kind == "position" else
                  f"heading error, {tex(hname)} [rad]", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)


def _error_panel(ax, team: _Team, t: np.ndarray, xd: np.ndarray, arr: np.ndarray,
                 full: np.ndarray, c: np.ndarray | None, sym: str,
                 switches: Sequence[float]) -> None:
    """||sym_j - x_d - c_j|| of the agents drawn on a log axis (``arr``: theirs, ``full``:
    every agent's), with the maximum over every agent when the team is sampled."""
    csub = np.zeros((len(team.idx), arr.shape[2])) if c is None else c[team.idx]
    err = np.linalg.norm(arr - xd[:, None, :] - csub[None], axis=2)
    _agent_lines(ax, team, t, _log_safe(err))
    _mark_switches(ax, t, switches)
    if team.sampled:
        if c is not None:
            full = np.asarray(full) - c[None]
        ax.plot(t, _log_safe(_norm_max_all(full, xd)), color="0.3",
                linewidth=1.6, label=f"max over all {team.m} agents")
        ax.legend(handles=[h for h, lab in zip(*ax.get_legend_handles_labels())
                           if lab.startswith("max over")], fontsize=7, loc="best")
    else:
        team.legend(ax, leader=False)
    ax.set_yscale("log")
    off = " - c_j" if c is not None else ""
    ax.set_ylabel(f"$\\|{sym}_j - x_d{off}\\|$")
    ax.grid(True, which="both", alpha=0.3)


def _inputs_figure(data, team: _Team, ctx: PlotContext) -> Figure:
    """The inputs: the chained velocity command (kinematic) or the actuator inputs
    (dynamic), with their limits; under saturation the law's demand against them."""
    t = np.asarray(data["t"])
    key, in_what = _input_key(data, team.law, ctx)
    limits = ctx.input_limits if key != "eta" else {}
    demand = _demanded(data, key, limits)
    inp = team.pick(_require(data, ("u_cmd" if key == "u" else "tau_cmd") if demand else key,
                              3))
    bound = max((max(abs(lo), abs(hi)) for lo, hi in limits.values()), default=0.0)
    # a demand beyond ten times its limits: its magnitude on a log axis against them
    logged = bool(demand and inp.size and bound > 0
                  and float(np.nanmax(np.abs(inp))) > 10 * bound)
    title = (f"{'demanded ' if demand else ''}{in_what} of {team.who}, {team.law} law")
    fig = _panels(team, t, _log_safe(np.abs(inp)) if logged else inp,
                  _input_labels(key, inp.shape[2], demand, logged, ctx), title, (8.0, 6.0),
                  ctx.switch_times)
    in_axes = fig.axes[:inp.shape[2]]
    _draw_limits(in_axes, limits, logged, bound)
    if demand:
        for k, ax in enumerate(in_axes):
            if k in limits:
                _note_demand(ax, inp[:, :, k], *limits[k], logged)
    note = "" if demand else _zoom_inputs(in_axes, t, inp)
    if note or limits:
        in_axes[0].set_title(title + note + ("\nred dashed: input limits; the robots receive "
                                             "the demand clipped to them" if limits else ""),
                             fontsize=9)
    return fig


def _demanded(data, key: str, limits: Mapping) -> bool:
    """Whether the inputs figure draws the law's demand (u_cmd / tau_cmd) under saturation:
    the received input is the demand clipped to the limits, a solid block where the demand
    chatters across a limit."""
    cmd_key = "u_cmd" if key == "u" else "tau_cmd"
    return bool(key != "eta" and limits and cmd_key in data
                and np.asarray(data[cmd_key]).shape == np.asarray(data[key]).shape)


def _input_labels(key: str, k: int, demand: bool, logged: bool,
                  ctx: PlotContext) -> list[str]:
    """The y labels of the ``k`` input panels: the spec's input names where it has them."""
    names = (list(ctx.input_names) if key != "eta" and len(ctx.input_names) == k
             else [f"{key}_{i + 1}" for i in range(k)])
    return [(f"|{tex(nm)}| demanded" if logged else tex(nm) + " demanded") if demand
            else tex(nm) for nm in names]


def _draw_limits(in_axes, limits: Mapping, logged: bool, bound: float) -> None:
    """The saturation limits as red dashed lines (on log axes: their magnitudes, kept in
    view)."""
    for k, (lo, hi) in limits.items():
        if k < len(in_axes):
            for v in ({abs(lo), abs(hi)} - {0.0} if logged else (lo, hi)):
                in_axes[k].axhline(v, color="red", linestyle="--", linewidth=1.4, zorder=6)
    if logged:
        for ax in in_axes:
            ax.set_yscale("log")
            ax.set_ylim(bottom=min(ax.get_ylim()[0], bound / 100))   # the limit in view


def _note_demand(ax, col: np.ndarray, lo: float, hi: float, logged: bool) -> None:
    """Write on a panel how often the demand ``col`` is outside [lo, hi] and its peak (a
    linear axis far exceeded is cut to keep the limits readable)."""
    frac = float(np.mean((col < lo) | (col > hi))) if col.size else 0.0
    peak = float(np.nanmax(np.abs(col))) if col.size else 0.0
    span = hi - lo
    if not logged and peak > max(abs(lo), abs(hi)) + span:     # the limits stay readable
        ax.set_ylim(lo - span, hi + span)
    x, y, ha, va = (0.01, 0.02, "left", "bottom") if logged else (0.99, 0.97, "right", "top")
    ax.text(x, y, f"demand outside the limits at {100 * frac:.0f} % of the samples; peak "
            f"|demand| {peak:.3g}", transform=ax.transAxes, ha=ha, va=va, fontsize=7,
            color="red", bbox=dict(facecolor="white", alpha=0.8, edgecolor="none"))


def _parameters_figure(data, parameter_names: Sequence[str], team: _Team,
                       ctx: PlotContext) -> Figure:
    """The parameter estimates a_hat (adaptive law) or the constant nominal a_bar (robust),
    with each agent's true value dotted where the context has them."""
    a_hat = team.pick(_require(data, "a_hat", 3))
    p = a_hat.shape[2]
    pnames = list(parameter_names or ())
    if len(pnames) != p:
        pnames = [f"a_{k + 1}" for k in range(p)]
    nominal = ctx.parameters_kind == "nominal"
    title = (rf"nominal parameters $\bar a$ of {team.who} (constant: the {team.law} law "
             "does not adapt)" if nominal else
             rf"parameter estimates $\hat a$ of {team.who}, {team.law} law")
    fig = _panels(team, np.asarray(data["t"]), a_hat,
                  [(r"$\bar a$: " if nominal else r"$\hat a$: ") + tex(name)
                   for name in pnames],
                  title
                  + ("\ndotted: each agent's true value" if ctx.true_parameters is not None
                     else ""), (8.0, max(3.0, 2.2 * p + 1.0)), ctx.switch_times)
    if ctx.true_parameters is not None and ctx.true_parameters.shape[1] == p:
        true = ctx.true_parameters[team.idx]
        for k, ax in enumerate(fig.axes[:p]):
            for j, c in enumerate(team.colors()):
                ax.axhline(true[j, k], color=c, linestyle=":", linewidth=1.2)
    return fig


def make_figures(data: Mapping[str, np.ndarray], parameter_names: Sequence[str],
                 agent_names: list[str], law: str, form: str,
                 context: PlotContext | None = None) -> dict[str, Figure]:
    """All figures at once, by file name (for tests and notebooks; write_plots streams)."""
    return dict(iter_figures(data, parameter_names, agent_names, law, form, context))


def _save_atomic(fig: Figure, path: Path) -> None:
    replace_file(path, lambda fh: fig.savefig(fh, format="png", dpi=DPI, bbox_inches="tight"),
                 mode=0o644)


def write_plots(data: dict[str, np.ndarray], parameter_names: Sequence[str], out_dir: Path,
                agent_names: list[str], law: str, form: str,
                context: PlotContext | None = None) -> list[Path]:
    """Write the PNG plots of one results folder and return their paths, in order.

    ``data`` holds the arrays of ``trajectory.npz``; at most ``MAX_AGENTS`` agents are drawn
    (evenly chosen, said in each title); ``parameter_names`` label the estimates a_hat.
    """
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the plot folder {out_dir}: {exc.strerror}") from exc
    written: list[Path] = []
    for name, fig in iter_figures(data, parameter_names, agent_names, law, form, context):
        path = out_dir / name
        try:
            _save_atomic(fig, path)
        except OSError as exc:
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc
        finally:
            fig.clear()
        written.append(path)
    return written
