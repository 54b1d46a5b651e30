"""Part hit: a cache hit of `chainsym generate SPEC` as a user sees it, a whole fresh process
(`python -m chainsym generate`), against two baselines timed in the same rounds: the bare
interpreter (`python -c pass`) and `python -c "import numpy"`. Interleaved rounds; per-round
ratios. Also timed in the same rounds: the same cache hit when the spec file has no record
(a copy with a comment of its own each time, read and validated with SymPy: what every hit
cost before the records). The spec is built (and its file's record written) before the rounds, so every timed
run is a cache hit; one extra run checks that the hit imports neither SymPy, NumPy, SciPy
nor CasADi (the figure would not measure what it names otherwise)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from . import cases
from .context import Ctx
from .timing import log, ratios, stats

SPEC = cases.PAPER
PROBE = """
import json, sys
from chainsym.cli import main
import io, contextlib
with contextlib.redirect_stdout(io.StringIO()) as out:
    code = main(["generate", sys.argv[1]])
print(json.dumps({"code": code, "hit": "cache hit" in out.getvalue().splitlines()[0],
                  "loaded": sorted(m for m in ("sympy", "numpy", "scipy", "casadi", "yaml")
                                   if m in sys.modules)}))
"""


def _env(ctx: Ctx) -> dict:
    env = dict(os.environ)
    env["CHAINSYM_GENERATED"] = str(ctx.root)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(cases.ROOT), env.get("PYTHONPATH"))
                                        if p)
    return env


def _wall(cmd: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(cases.ROOT),
                       timeout=300)
    t = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"{cmd} failed:\n{r.stderr[-2000:]}")
    return t


def part_hit(ctx: Ctx, res: dict) -> None:
    env = _env(ctx)
    py = sys.executable
    cmds = {"python -c pass": [py, "-c", "pass"],
            "python -c 'import numpy'": [py, "-c", "import numpy"],
            "chainsym generate (cache hit)": [py, "-m", "chainsym", "generate", str(SPEC)]}
    _wall(cmds["chainsym generate (cache hit)"], env)         # build, and record the file
    r = subprocess.run([py, "-c", PROBE, str(SPEC)], capture_output=True, text=True, env=env,
                       cwd=str(cases.ROOT), timeout=300)
    probe = json.loads(r.stdout.strip().splitlines()[-1])
    rounds = 3 if ctx.args.quick else 7
    fresh = "chainsym generate (cache hit, spec read: no record)"
    samples = {k: [] for k in [*cmds, fresh]}
    text = SPEC.read_text()
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(rounds):
            for k, cmd in cmds.items():
                samples[k].append(_wall(cmd, env))
            copy = Path(tmp) / f"paper-{i}.yaml"
            copy.write_text(text + f"\n# round {i} {time.time_ns()}\n")
            samples[fresh].append(_wall([py, "-m", "chainsym", "generate", str(copy)], env))
    hit = samples["chainsym generate (cache hit)"]
    out = {"spec": SPEC.name, "rounds": rounds, "probe": probe,
           "s": {k: stats(v) for k, v in samples.items()}, "samples": samples,
           "ratio_vs_pass": ratios(hit, samples["python -c pass"]),
           "ratio_vs_numpy": ratios(hit, samples["python -c 'import numpy'"]),
           "read_vs_numpy": ratios(samples[fresh], samples["python -c 'import numpy'"]),
           "read_over_hit": ratios(samples[fresh], hit)}
    res["hit"] = out
    log(f"cache hit {SPEC.name}: " + ", ".join(f"{k} {out['s'][k]['median']:.3f} s"
                                               for k in cmds)
        + f"; hit / import numpy {out['ratio_vs_numpy']['median']:.2f}x; imports "
        f"{probe['loaded'] or 'none of SymPy, NumPy, SciPy, CasADi, PyYAML'}")


def hit_rows(res: dict, add) -> None:
    h = res.get("hit")
    if not h:
        return
    clean = h["probe"]["hit"] and "sympy" not in h["probe"]["loaded"]
    for k, st in h["s"].items():
        add(f"generate cache hit, whole process: {k}", None, st, "s")
    key = "chainsym generate (cache hit)"
    add("generate cache hit, whole process (target <= 0.5 s)", None, h["s"][key], "s",
        None, "<= 0.5 s", h["s"][key]["median"] <= 0.5 and clean,
        "imports " + (", ".join(h["probe"]["loaded"]) or "no SymPy/NumPy/SciPy/CasADi"))
    add("generate cache hit / python -c 'import numpy'", None, h["ratio_vs_numpy"], "x",
        note="per-round ratios")
    add("generate cache hit / python -c pass", None, h["ratio_vs_pass"], "x",
        note="per-round ratios")
    add("generate cache hit, spec read (no record) / python -c 'import numpy'", None,
        h["read_vs_numpy"], "x", note="per-round ratios")
    add("generate cache hit, spec read (no record) / with its record", None,
        h["read_over_hit"], "x", note="per-round ratios")
