"""The plots of a sweep: ``heatmap.png`` (when exactly two --set paths vary: the mean over
seeds of max_final_z_error on the grid), ``errors.png`` (max_final_z_error of every run,
grouped by combination: its distribution over seeds) and ``failures.txt`` (one line per run
that did not complete: its values, seed, status and reason)."""

from __future__ import annotations

import math
from pathlib import Path

METRIC = "max_final_z_error"


def _finite(v) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def write_plots(folder: Path, table: list[dict], paths: list[str], seeds) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    folder = Path(folder)
    made = []
    failed = [r for r in table if r.get("status") != "complete"]
    lines = [", ".join([f"{p}={r.get(p)}" for p in paths] + [f"seed={r.get('seed')}",
                                                             r.get("status") or "",
                                                             r.get("reason") or ""])
             for r in failed]
    (folder / "failures.txt").write_text("".join(f"{ln}\n" for ln in lines) or
                                         "no failed or incomplete runs\n")
    made.append(folder / "failures.txt")
    varying = [p for p in paths if len({r.get(p) for r in table}) > 1]
    if len(varying) == 2:
        a, b = varying
        xs = list(dict.fromkeys(r.get(a) for r in table))
        ys = list(dict.fromkeys(r.get(b) for r in table))
        grid = [[math.nan] * len(ys) for _ in xs]
        for i, x in enumerate(xs):
            for j, y in enumerate(ys):
                vals = [r.get(METRIC) for r in table if r.get(a) == x and r.get(b) == y
                        and _finite(r.get(METRIC))]
                if vals:
                    grid[i][j] = sum(vals) / len(vals)
        fig, ax = plt.subplots(figsize=(1.5 + 1.4 * len(ys), 1.2 + 0.8 * len(xs)))
        im = ax.imshow(grid, cmap="viridis", aspect="auto")
        ax.set_xticks(range(len(ys)), [str(y) for y in ys])
        ax.set_yticks(range(len(xs)), [str(x) for x in xs])
        ax.set_xlabel(b)
        ax.set_ylabel(a)
        finite = [v for row in grid for v in row if math.isfinite(v)]
        mid = (min(finite) + max(finite)) / 2 if finite else 0.0
        for i in range(len(xs)):
            for j in range(len(ys)):
                if math.isfinite(grid[i][j]):
                    ax.text(j, i, f"{grid[i][j]:.3e}", ha="center", va="center",
                            color="k" if grid[i][j] > mid else "w", fontsize=8)
        fig.colorbar(im, ax=ax, label=f"{METRIC}" + (" (mean over seeds)" if seeds else ""))
        ax.set_title("sweep: final tracking error")
        fig.tight_layout()
        fig.savefig(folder / "heatmap.png", dpi=110)
        plt.close(fig)
        made.append(folder / "heatmap.png")
    groups: dict = {}
    for r in table:
        label = ", ".join(str(r.get(p)) for p in paths) or "spec"
        if _finite(r.get(METRIC)):
            groups.setdefault(label, []).append(r[METRIC])
    if groups:
        fig, ax = plt.subplots(figsize=(max(4.0, 0.8 * len(groups) + 2), 3.5))
        for k, (label, vals) in enumerate(groups.items()):
            ax.scatter([k] * len(vals), vals, s=14)
        if all(v > 0 for vs in groups.values() for v in vs):
            ax.set_yscale("log")
        ax.set_xticks(range(len(groups)), list(groups), rotation=30, ha="right", fontsize=7)
        ax.set_ylabel(METRIC)
        ax.set_title("error over seeds, per combination" if seeds else "error per run")
        fig.tight_layout()
        fig.savefig(folder / "errors.png", dpi=110)
        plt.close(fig)
        made.append(folder / "errors.png")
    return made
