"""``chainsym animate``: a results folder as a GIF (Pillow) or an MP4 (ffmpeg).

Each frame shows the robots as oriented glyphs at their positions, the leader, the graph's
links between the robots (and from the leader to the robots that hear it), a trail of the
last ``trail`` seconds and the time. Positions and headings come from the summary's
``position``/``heading`` (the model's ``position``/``heading`` when the spec declares them,
else the first two configuration variables and, when the configuration has one named
theta, that heading); without a heading a glyph points along its direction of motion.
Results written before these keys existed are read with the same defaults.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from ..errors import OutputError, SpecError
from ..fileio import file_sha256

#: dots per inch of the frames: a W x H inch figure gives frames of W*DPI x H*DPI pixels
DPI = 80
#: most bytes the frames of one animation may hold (one byte a pixel once quantised)
MAX_FRAME_BYTES = 1 << 30
#: the comment chainsym writes into its GIFs (an existing GIF without it is not replaced)
GIF_COMMENT = b"chainsym animation"


def _load(folder: Path) -> tuple[dict, dict]:
    """(summary.json, trajectory.npz arrays) of a results folder, checked to belong to
    each other; a SpecError naming what is wrong otherwise."""
    import zipfile
    folder = Path(folder)
    summ, traj = folder / "summary.json", folder / "trajectory.npz"
    hint = "simulate again to rewrite the results folder"
    if not folder.is_dir() or not summ.is_file() or not traj.is_file():
        raise SpecError("RESULTS", f"{folder} is not a chainsym results folder (it needs "
                        "summary.json and trajectory.npz)", "give the folder chainsym "
                        "simulate wrote, e.g. results/<spec>/<law>")
    try:
        doc = json.loads(summ.read_text())
    except (OSError, ValueError) as exc:
        raise SpecError("RESULTS", f"cannot read {summ}: {exc}", hint) from None
    if not isinstance(doc, dict):
        raise SpecError("RESULTS", f"{summ} is not a chainsym summary (it holds a "
                        f"{type(doc).__name__}, not a mapping)", hint)
    want = doc.get("trajectory_sha256")
    if want is not None and file_sha256(traj) != want:
        raise SpecError("RESULTS", f"{summ} does not belong to {traj.name} (the "
                        "trajectory's checksum differs: another run's files)", hint)
    try:
        with np.load(traj, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise SpecError("RESULTS", f"cannot read {traj}: it is damaged or not a chainsym "
                        f"trajectory ({type(exc).__name__}: {str(exc)[:80]})", hint) from None
    if "t" not in data or data["t"].size < 2:
        raise SpecError("RESULTS", f"{folder} holds fewer than two recorded samples",
                        "simulate with a smaller --record-every or a longer --t-final")
    states = data.get("q", data.get("x"))
    m = len(doc.get("agent_names") or doc.get("agents") or [])
    if states is None or states.ndim != 3 or (m and states.shape[1] != m):
        raise SpecError("RESULTS", f"{summ} does not belong to {traj.name} ({m} agents in "
                        f"the summary, arrays of shape "
                        f"{None if states is None else states.shape})", hint)
    return doc, data


def _ours(out: Path) -> bool:
    """Whether the file at ``out`` is an animation chainsym wrote (a GIF carrying its
    comment, or a file inside a chainsym results folder)."""
    from .results import is_results_folder
    if is_results_folder(out.parent):
        return True
    try:
        with open(out, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError:
        return False
    return head.startswith(b"GIF8") and GIF_COMMENT in head


def _geometry(doc: dict, data: dict):
    """(positions N x m x 2, headings N x m or None, leader N x 2, leader heading or None,
    axis labels)."""
    names = doc.get("configuration") or []
    if "q" in data and "qd" in data:
        states, lead = data["q"], data["qd"]
    else:
        states, lead = data["x"], data["xd"]
        names = doc.get("state_names") or [f"x{i + 1}" for i in range(states.shape[2])]
    pos = doc.get("position")
    head = doc.get("heading", "auto")
    if not pos:
        pos = [0, 1]
    if head == "auto":
        head = next((i for i, n in enumerate(names) if str(n).lower() in ("theta", "psi",
                                                                           "phi")), None)
    P = states[:, :, pos]
    Pd = lead[:, pos]
    H = states[:, :, head] if head is not None else None
    Hd = lead[:, head] if head is not None else None
    labels = [str(names[i]) if i < len(names) else f"q{i + 1}" for i in pos]
    return P, H, Pd, Hd, labels


def _glyph_points(fig, ax, P: np.ndarray, Pd: np.ndarray) -> float:
    """Marker size (points) of a robot's glyph, scaled to the team's spread: a third of
    the median over the frames of the robots' RMS distance from their centroid (the
    leader included), so that glyphs of a spread-out team do not hide each other; between
    6 and 14 points (a team converged onto one point overlaps at any size)."""
    pts = np.concatenate([P, Pd[:, None, :]], axis=1)                    # F x (m+1) x 2
    width, height = fig.get_size_inches()
    box = ax.get_position()
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    per_unit = min(box.width * width * 72 / max(x1 - x0, 1e-12),
                   box.height * height * 72 / max(y1 - y0, 1e-12))
    centre = np.nanmean(pts, axis=1, keepdims=True)
    rms = np.sqrt(np.nanmean(np.sum((pts - centre) ** 2, axis=2), axis=1))
    spread = float(np.nanmedian(rms)) if np.isfinite(rms).any() else 0.0
    return float(np.clip(spread / 3 * per_unit, 6.0, 14.0))


def _motion_heading(P: np.ndarray) -> np.ndarray:
    """Headings from the direction of motion (samples along axis 0)."""
    d = np.gradient(P, axis=0)
    return np.arctan2(d[..., 1], d[..., 0])


def _gif_writer():
    """A PillowWriter that keeps each frame quantised (one byte a pixel, not four) and
    writes chainsym's comment into the GIF."""
    from matplotlib.animation import PillowWriter

    class GifWriter(PillowWriter):
        def grab_frame(self, **savefig_kwargs):
            super().grab_frame(**savefig_kwargs)
            self._frames[-1] = self._frames[-1].convert("RGB").quantize(256)

        def finish(self):
            self._frames[0].save(self.outfile, save_all=True,
                                 append_images=self._frames[1:],
                                 duration=int(1000 / self.fps), loop=0,
                                 comment=GIF_COMMENT)
    return GifWriter


def animate(results: str | Path, out: str | Path | None = None, fps: int = 15,
            trail: float = 3.0, frames: int = 150, size: tuple[float, float] = (6.0, 6.0)
            ) -> tuple[Path, str, int]:
    """Write the animation of the results folder ``results``; returns (file, writer, frames)
    where writer is "pillow" (GIF) or "ffmpeg" (MP4)."""
    from matplotlib.figure import Figure
    _check_options(fps, trail, frames, size)
    results = Path(results)
    doc, data = _load(results)
    out = Path(out) if out is not None else results / "animation.gif"
    _check_out(out, frames, size)
    scene = _Scene(doc, data, frames)
    fig = Figure(figsize=tuple(size), dpi=DPI)
    frame = _Frame(fig, scene, doc, trail)
    return _write(fig, frame, scene.idx, out, fps)


def _check_options(fps: int, trail: float, frames: int, size: tuple[float, float]) -> None:
    """A SpecError naming the first of --fps, --frames, --trail and --size out of range."""
    for name, val, low in (("--fps", fps, 1), ("--frames", frames, 2)):
        if not isinstance(val, int) or val < low:
            raise SpecError(name, f"must be a whole number >= {low}, got {val}",
                            f"give e.g. {name} {15 if name == '--fps' else 100}")
    if not np.isfinite(trail) or trail < 0:
        raise SpecError("--trail", f"must be a number of seconds >= 0, got {trail}",
                        "give e.g. --trail 3")
    if len(size) != 2 or not all(np.isfinite(s) and 1 <= s <= 40 for s in size):
        raise SpecError("--size", f"must be two sizes in inches between 1 and 40, got {size}",
                        "give e.g. --size 6 6")


def _check_out(out: Path, frames: int, size: tuple[float, float]) -> None:
    """Refuse an ``out`` that cannot or may not be written (a .gif or .mp4, ffmpeg there for
    an MP4, a file chainsym wrote or none) and GIF frames over ``MAX_FRAME_BYTES``."""
    import matplotlib
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise OutputError(f"cannot write {out}: the animation is a .gif or an .mp4",
                          "give --out FILE.gif or FILE.mp4")
    if suffix == ".mp4" and shutil.which(matplotlib.rcParams["animation.ffmpeg_path"]) is None:
        raise OutputError(f"cannot write {out}: ffmpeg is not installed", "give --out "
                          "FILE.gif (written with Pillow), or install ffmpeg")
    if out.exists() and not out.is_file():
        raise OutputError(f"cannot write {out}: it is not a regular file",
                          "give --out a new file or a regular file to replace")
    if out.exists() and not _ours(out):
        raise OutputError(f"cannot write {out}: it exists and chainsym did not write it",
                          "give --out a new file, or remove that one yourself")
    pixels = int(size[0] * DPI) * int(size[1] * DPI)
    if pixels * frames > MAX_FRAME_BYTES and suffix == ".gif":
        fit = max(2, MAX_FRAME_BYTES // pixels)
        raise SpecError("--frames", f"{frames} frames of {int(size[0] * DPI)} x "
                        f"{int(size[1] * DPI)} pixels need about "
                        f"{pixels * frames / 2 ** 30:.2g} GiB (more than "
                        f"{MAX_FRAME_BYTES / 2 ** 30:g} GiB)",
                        f"give --frames {fit} or a smaller --size")


class _Scene:
    """What the frames show: the positions and headings of the agents drawn (a large team
    sampled as the plots sample it) and of the leader, the samples shown as frames and the
    graph's links and leader pins among the agents drawn."""

    def __init__(self, doc: dict, data: dict, frames: int):
        from .plots import MAX_AGENTS, select_agents
        self.t = data["t"]
        P, H, self.Pd, Hd, self.labels = _geometry(doc, data)
        if H is None:
            H, Hd = _motion_heading(P), _motion_heading(self.Pd)
        agent_names = doc.get("agent_names") or [a.get("name", f"agent {j + 1}") for j, a in
                                                enumerate(doc.get("agents", []))]
        drawn = select_agents(P.shape[1], MAX_AGENTS)   # as the plots sample a large team
        if drawn.size < P.shape[1]:
            P, H = P[:, drawn], H[:, drawn]
            agent_names = [agent_names[j] for j in drawn] if agent_names else agent_names
        self.P, self.H, self.Hd, self.agent_names = P, H, Hd, agent_names
        self.N, self.m = P.shape[0], P.shape[1]
        self.idx = np.unique(np.linspace(0, self.N - 1, min(frames, self.N)).round()
                             .astype(int))
        self.index = {n: j for j, n in enumerate(agent_names)}
        # the links and pins among the agents drawn (a line each: the drawn team's only)
        self.edges = [e for e in doc.get("graph", {}).get("edges", [])
                      if e[0] in self.index and e[1] in self.index]
        self.pinned = [e for e in doc.get("graph", {}).get("leader", [])
                       if e[0] in self.index]


def _axes(fig, scene: _Scene, doc: dict):
    """The axes of the frames, spanning every position shown (equal scales, the legend to
    their right), labelled with the position's names and units and titled with the run."""
    from .plots import tex
    ax = fig.add_axes((0.13, 0.1, 0.64, 0.8))       # the legend goes to the right of it
    allp = np.concatenate([scene.P.reshape(-1, 2), scene.Pd])
    lo, hi = np.nanmin(allp, axis=0), np.nanmax(allp, axis=0)
    pad = 0.08 * max(float(np.max(hi - lo)), 1e-6)
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    # metres where the spec declares model.position (summary.json then has min_distance)
    units = doc.get("position_units") or (["m", "m"] if "min_distance" in doc else
                                          [None, None])
    labels = scene.labels
    ax.set_xlabel(tex(labels[0]) + (f" [{units[0]}]" if units[0] else ""))
    ax.set_ylabel(tex(labels[1]) + (f" [{units[1]}]" if units[1] else ""))
    return ax


class _Frame:
    """The artists of one frame (links, leader pins, trails, glyphs, the time) and ``draw``,
    which moves them to a sample."""

    def __init__(self, fig, scene: _Scene, doc: dict, trail: float):
        import matplotlib
        self.scene = s = scene
        ax = _axes(fig, s, doc)
        ms = _glyph_points(fig, ax, s.P[s.idx], s.Pd[s.idx])
        ax.set_title(f"{doc.get('spec_name', '')}: {doc.get('law', '')} law")
        colors = [matplotlib.colormaps["tab10"](j % 10) for j in range(s.m)]
        self.link_lines = [ax.plot([], [], color="0.7", lw=0.8, zorder=1)[0] for _ in s.edges]
        self.lead_lines = [ax.plot([], [], color="0.6", lw=0.8, ls="--", zorder=1)[0]
                           for _ in s.pinned]
        self.trails = [ax.plot([], [], color=colors[j], lw=1.0, alpha=0.6, zorder=2)[0]
                       for j in range(s.m)]
        self.lead_trail = ax.plot([], [], color="k", lw=1.0, alpha=0.5, zorder=2)[0]
        names = s.agent_names
        self.glyphs = [ax.plot([], [], ls="none", marker=">", ms=ms, color=colors[j],
                               zorder=3, markeredgecolor="white", markeredgewidth=0.4,
                               label=names[j] if j < len(names) and j < 10 else None)[0]
                       for j in range(s.m)]
        self.lead_glyph = ax.plot([], [], ls="none", marker=">", ms=1.2 * ms, color="k",
                                  zorder=4, markeredgecolor="white", markeredgewidth=0.4,
                                  label="leader")[0]
        self.stamp = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top",
                             family="monospace")
        ax.legend(loc="upper left", bbox_to_anchor=(1.03, 1.0), borderaxespad=0.0,
                  fontsize="small", markerscale=8.0 / ms)
        dt_rec = float(s.t[1] - s.t[0]) if s.N > 1 else 1.0
        self.back = int(round(trail / dt_rec)) if dt_rec > 0 else 0

    def draw(self, k: int) -> None:
        """Move every artist to sample ``k`` (trails from ``back`` samples earlier)."""
        s = self.scene
        P, Pd = s.P, s.Pd
        k0 = max(0, k - self.back)
        for j in range(s.m):
            self.trails[j].set_data(P[k0:k + 1, j, 0], P[k0:k + 1, j, 1])
            self.glyphs[j].set_data([P[k, j, 0]], [P[k, j, 1]])
            self.glyphs[j].set_marker(_arrow(s.H[k, j]))
        self.lead_trail.set_data(Pd[k0:k + 1, 0], Pd[k0:k + 1, 1])
        self.lead_glyph.set_data([Pd[k, 0]], [Pd[k, 1]])
        self.lead_glyph.set_marker(_arrow(s.Hd[k]))
        for line, (a, b, *_) in zip(self.link_lines, s.edges):
            i, j = s.index.get(a), s.index.get(b)
            if i is not None and j is not None:
                line.set_data([P[k, i, 0], P[k, j, 0]], [P[k, i, 1], P[k, j, 1]])
        for line, (a, *_) in zip(self.lead_lines, s.pinned):
            j = s.index.get(a)
            if j is not None:
                line.set_data([Pd[k, 0], P[k, j, 0]], [Pd[k, 1], P[k, j, 1]])
        self.stamp.set_text(f"t = {s.t[k]:7.2f} s")


def _arrow(angle: float):
    """A glyph's marker: matplotlib's ">" turned by ``angle`` (rad)."""
    from matplotlib.markers import MarkerStyle
    from matplotlib.transforms import Affine2D
    return MarkerStyle(">", transform=Affine2D().rotate(float(angle)))


def _write(fig, frame: _Frame, idx: np.ndarray, out: Path, fps: int) -> tuple[Path, str, int]:
    """Draw the frames ``idx`` into a temporary file beside ``out`` and rename it into
    place (removed on any failure); returns (file, writer, frames)."""
    from matplotlib.animation import FFMpegWriter
    gif = out.suffix.lower() == ".gif"
    writer = _gif_writer()(fps=fps) if gif else FFMpegWriter(fps=fps)
    kind = "pillow" if gif else "ffmpeg"
    tmp = out.with_name(f".{out.name}.tmp{out.suffix}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with writer.saving(fig, str(tmp), DPI):
            for k in idx:
                frame.draw(int(k))
                writer.grab_frame()
        tmp.replace(out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {out}: {exc.strerror or exc}",
                          "choose a writable --out") from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out, kind, int(idx.size)
