"""The plots of a sweep: ``heatmap.png`` (when exactly two --set paths vary: the mean over
seeds of max_final_z_error on the grid), ``errors.png`` (max_final_z_error of every run,
grouped by combination: its distribution over seeds) and ``failures.txt`` (one line per run
that did not complete: its values, seed, status and reason)."""

from __future__ import annotations

import math
from pathlib import Path

METRIC = "max_final_z_error"
#: how the metric reads in a figure
METRIC_LABEL = r"max final $\|z_j - x_d - c_j\|$ over the agents"


def _short(path: str) -> str:
    """The field name of a dotted path (``controller.eps`` -> ``eps``)."""
    return path.rsplit(".", 1)[-1]


def _norm(values):
    """A colour scale that does not exaggerate: from 0 to the largest value, or
    logarithmic when the values span more than a factor of 10."""
    from matplotlib.colors import LogNorm, Normalize
    lo, hi = min(values), max(values)
    if lo > 0 and hi / lo > 10:
        return LogNorm(vmin=lo, vmax=hi), "log"
    if hi > 0 and lo >= 0:
        return Normalize(vmin=0.0, vmax=hi), "linear from 0"
    return Normalize(vmin=lo, vmax=hi if hi > lo else lo + 1.0), "linear"


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def write_plots(folder: Path, table: list[dict], paths: list[str], seeds) -> list[Path]:
    """Write failures.txt, heatmap.png (two varying paths) and errors.png into ``folder``;
    returns the files written, in that order."""
    import matplotlib
    matplotlib.use("Agg")
    folder = Path(folder)
    made = [_write_failures(folder, table, paths)]
    varying = [p for p in paths if len({r.get(p) for r in table}) > 1]
    if len(varying) == 2:
        made.append(_heatmap(folder, table, *varying, seeds))
    groups = _metric_groups(table, varying or paths)
    if groups:
        made.append(_errors_plot(folder, groups, seeds))
    return made


def _write_failures(folder: Path, table: list[dict], paths: list[str]) -> Path:
    """failures.txt: one line per run that did not complete (values, seed, status, reason)."""
    failed = [r for r in table if r.get("status") != "complete"]
    lines = [", ".join([f"{p}={r.get(p)}" for p in paths] + [f"seed={r.get('seed')}",
                                                             r.get("status") or "",
                                                             r.get("reason") or ""])
             for r in failed]
    (folder / "failures.txt").write_text("".join(f"{ln}\n" for ln in lines) or
                                         "no failed or incomplete runs\n")
    return folder / "failures.txt"


def _mean_grid(table: list[dict], a: str, b: str):
    """(values of ``a``, values of ``b``, the mean over seeds of the metric in each cell:
    NaN where no run of the cell has a finite one)."""
    xs = list(dict.fromkeys(r.get(a) for r in table))
    ys = list(dict.fromkeys(r.get(b) for r in table))
    grid = [[math.nan] * len(ys) for _ in xs]
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            vals = [r.get(METRIC) for r in table if r.get(a) == x and r.get(b) == y
                    and _finite(r.get(METRIC))]
            if vals:
                grid[i][j] = sum(vals) / len(vals)
    return xs, ys, grid


def _heatmap(folder: Path, table: list[dict], a: str, b: str, seeds) -> Path:
    """heatmap.png: the metric over the grid of the two varying paths ``a`` and ``b``."""
    import matplotlib.pyplot as plt
    xs, ys, grid = _mean_grid(table, a, b)
    finite = [v for row in grid for v in row if math.isfinite(v)]
    norm, scale = _norm(finite) if finite else (None, "")
    fig, ax = plt.subplots(figsize=(max(5.0, 2.8 + 1.4 * len(ys)),
                                    max(3.2, 1.6 + 0.8 * len(xs))))
    im = ax.imshow(grid, cmap="viridis", aspect="auto", norm=norm)
    ax.set_xticks(range(len(ys)), [f"{_short(b)} = {y}" for y in ys])
    ax.set_yticks(range(len(xs)), [f"{_short(a)} = {x}" for x in xs])
    ax.set_xlabel(b)
    ax.set_ylabel(a)
    for i in range(len(xs)):
        for j in range(len(ys)):
            if math.isfinite(grid[i][j]):
                shade = norm(grid[i][j]) if norm is not None else 0.0
                ax.text(j, i, f"{grid[i][j]:.4g}", ha="center", va="center",
                        color="k" if shade > 0.5 else "w", fontsize=8)
    bar = fig.colorbar(im, ax=ax)
    bar.set_label(METRIC_LABEL + ("\n(mean over seeds)" if seeds else "") +
                  f"; colour scale {scale}", fontsize=8)
    spread = (max(finite) - min(finite)) / max(abs(max(finite)), 1e-300) if finite else 0
    ax.set_title(f"sweep: final tracking error over {_short(a)} and {_short(b)}\n"
                 f"(the cells differ by up to {100 * spread:.3g} %)", fontsize=9)
    fig.tight_layout()
    fig.savefig(folder / "heatmap.png", dpi=110)
    plt.close(fig)
    return folder / "heatmap.png"


def _metric_groups(table: list[dict], shown: list[str]) -> dict[str, list[float]]:
    """The finite metrics of the runs, grouped by their values of the paths ``shown``."""
    groups: dict = {}
    for r in table:
        label = ", ".join(f"{_short(p)}={r.get(p)}" for p in shown) or "spec"
        if _finite(r.get(METRIC)):
            groups.setdefault(label, []).append(r[METRIC])
    return groups


def _errors_plot(folder: Path, groups: dict[str, list[float]], seeds) -> Path:
    """errors.png: the metric of every run, one column per combination (its spread over
    seeds; a log axis when the values span more than a factor of 10)."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(max(4.0, 0.8 * len(groups) + 2), 3.5))
    for k, (label, vals) in enumerate(groups.items()):
        ax.scatter([k] * len(vals), vals, s=14)
    every = [v for vs in groups.values() for v in vs]
    if all(v > 0 for v in every) and max(every) / min(every) > 10:
        ax.set_yscale("log")
    ax.set_xticks(range(len(groups)), list(groups), rotation=30, ha="right", fontsize=7)
    ax.set_ylabel(METRIC_LABEL.replace(" over the agents", ""))
    ax.set_title("final tracking error over seeds, per combination" if seeds else
                 "final tracking error per run", fontsize=9)
    fig.tight_layout()
    fig.savefig(folder / "errors.png", dpi=110)
    plt.close(fig)
    return folder / "errors.png"
