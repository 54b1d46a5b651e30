"""Results of a run: trajectory.npz, summary.json and plots, written atomically.

Everything is written into a temporary sibling folder and renamed into place, so a results
folder is either the previous complete one or the new one, never half-written.
"""

from __future__ import annotations

import json
import os
import shutil
import uuid
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import OutputError


def write_results(out_dir: Path, data: dict[str, np.ndarray], summary: dict,
                  plots: Callable[[Path], list] | None = None) -> Path:
    out_dir = Path(out_dir)
    parent = out_dir.parent
    tmp = parent / f".{out_dir.name}.tmp-{uuid.uuid4().hex[:8]}"
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp.mkdir()
        with open(tmp / "trajectory.npz", "wb") as fh:
            np.savez_compressed(fh, **data)
        files = ["trajectory.npz", "summary.json"]
        if plots is not None:
            made = plots(tmp)
            files += [Path(p).name for p in made]
        summary = dict(summary, files=sorted(files))
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
        if out_dir.exists():
            trash = parent / f".{out_dir.name}.old-{uuid.uuid4().hex[:8]}"
            os.rename(out_dir, trash)
            os.rename(tmp, out_dir)
            shutil.rmtree(trash, ignore_errors=True)
        else:
            os.rename(tmp, out_dir)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot write results to {out_dir}: {exc.strerror or exc}",
                          "choose a writable folder with --out, or free some space") from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
