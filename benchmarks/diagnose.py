"""Where does chainsym's compiled hot loop lose against hand C? (part `diagnose` of run.py)

chainsym's own driver (the artifact's libchainsym.so, unchanged) runs with its generated
per-agent pre_kin / mid_kin swapped for hand-written functions with the same calling
convention (benchmarks/diagnose/agent_fns.c):

  (a) as generated          the artifact as chainsym builds it
  (a) pre_min + mid_min     the same law with the fewest libm calls the pre/mid split allows
                            (sincos of theta and beta in each), exp(-c t) and sin t per agent
  (a) pre_min + mid_hoist   and exp(-c t) + floor, P(t) once per stage time
  (e) scalar, recompute     hand C whose law loop recomputes sin/cos like mid must
  (e) scalar                hand C (trigonometry computed once per agent and stage)

so (as generated -> pre_min+mid_hoist) is what the generated arithmetic costs, (pre_min +
mid_hoist -> e recompute) what the driver's structure costs (an indirect call per agent and
stage, AoS state, runtime n, separate sweeps), and (e recompute -> e) what recomputing the
trigonometry in a second function costs. Also counts the libm calls in the generated code.
"""

from __future__ import annotations

import ctypes as C
import re
import shutil
import subprocess
from pathlib import Path

HERE = Path(__file__).resolve().parent

import handc  # noqa: E402

SWAPS = {
    "a-gen": {},
    "a-premin-midmin": {"pre": "pre_min", "mid": "mid_min"},
    "a-premin-midhoist": {"pre": "pre_min", "mid": "mid_hoist"},
}


def build_agent_fns(flags, outdir: Path) -> Path:
    outdir.mkdir(parents=True, exist_ok=True)
    out = outdir / "libagent_fns.so"
    src = HERE / "diagnose" / "agent_fns.c"
    if out.is_file() and out.stat().st_mtime > src.stat().st_mtime:
        return out
    tmp = out.with_suffix(".tmp.so")
    subprocess.run([handc.cc(), *flags, "-shared", str(src), "-o", str(tmp), "-lm"], check=True)
    tmp.replace(out)
    return out


def libm_calls(lib: Path, symbol: str) -> dict:
    """Calls through the PLT (libm) in one exported function of a shared library."""
    objdump = shutil.which("objdump")
    if objdump is None:
        return {}
    text = subprocess.run([objdump, "-d", "--no-show-raw-insn", str(lib)], capture_output=True,
                          text=True).stdout
    m = re.search(rf"<{re.escape(symbol)}>:\n(.*?)\n\n", text, re.S)
    if not m:
        return {}
    calls: dict[str, int] = {}
    for fn in re.findall(r"(?:call|jmp)\s+\S+\s+<(\w+)@plt>", m.group(1)):
        calls[fn] = calls.get(fn, 0) + 1
    return calls


def swapped_engine(ctx, spec, which: str):
    """ctx.engine(spec) with its pre/mid function pointers replaced (single thread only:
    mid_hoist keeps a static per-t cache)."""
    im = ctx.engine(spec)
    swap = SWAPS[which]
    if swap:
        lib = C.CDLL(str(build_agent_fns(ctx.art.manifest["flags"], ctx.build_dir)))
        im._agent_lib = lib
        for stage, fn in swap.items():
            getattr(im.cr.eng.P, stage).f = C.cast(getattr(lib, fn), C.c_void_p).value
        res = im.cr.run(0, 0)
        if res.status != 0:
            raise RuntimeError(f"swapped engine failed: {res}")
    return im
