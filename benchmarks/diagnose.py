"""What the compiled hot loop is made of (part `diagnose` of run.py).

* libm calls per agent and stage in the generated kernels of the kinematic law (counted in
  the kernel C source: pre, the stage's final kernel, out) against the hand-written C (two
  sines and two cosines per agent and stage: theta and beta);
* the kernel split: the time-only terms hoisted to once per stage (h), and the cache k1
  that pre hands to the final kernel;
* whether the -ffast-math build calls glibc's vector libm (_ZGV* symbols), i.e. whether the
  agent loops were vectorised across agents;
* the per-stage cost that does not depend on m: a leader-only run (m = 0), ns per step.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

_CALL = re.compile(r"\b(sin|cos|tan|exp|log|sqrt|pow|atan2|tanh|sincos)\(")


def kernel_calls(source: Path) -> dict[str, dict[str, int]]:
    """{kernel function: {libm function: calls in its body}} from a kernel_<law>.c file."""
    text = source.read_text()
    out: dict[str, dict[str, int]] = {}
    for m in re.finditer(r"^static \w+ (cs_\w+)\(.*?\n}\n", text, re.S | re.M):
        calls: dict[str, int] = {}
        for fn in _CALL.findall(m.group(0).split("{", 1)[1]):
            calls[fn] = calls.get(fn, 0) + 1
        out[m.group(1)] = calls
    return out


def vector_libm(lib: Path) -> list[str]:
    """The vector libm entry points (_ZGV...) a shared library calls."""
    nm = shutil.which("nm")
    if nm is None:
        return []
    text = subprocess.run([nm, "-D", str(lib)], capture_output=True, text=True).stdout
    return sorted({ln.split()[-1] for ln in text.splitlines() if "_ZGV" in ln})
