"""External programs chainsym runs (the C compiler, pdflatex): each in a process group of
its own, stopped with everything it started when it overruns its time or the caller is
interrupted, and a time limit read from one environment variable per tool."""

from __future__ import annotations

import math
import os
import signal
import subprocess

from .errors import ChainsymError


def kill_group(proc: subprocess.Popen) -> None:
    """SIGKILL ``proc``'s process group (``proc`` itself where the group is gone)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except OSError:
        try:
            proc.kill()
        except OSError:
            pass


def seconds_from(variable: str, default: float, error: type[ChainsymError]) -> float:
    """A positive, finite number of seconds from the environment ``variable``, else
    ``default``; ``error(message, hint)`` for anything else in it."""
    text = os.environ.get(variable, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise error(f"{variable} must be a positive number of seconds, got '{text[:40]}'",
                    f"set e.g. {variable}={int(max(60, default * 4))}, or unset it")
    return value


def run_limited(cmd: list[str], cwd, seconds: float) -> tuple[int | None, bytes]:
    """Run ``cmd`` (stdin closed, stderr into stdout) for at most ``seconds``: (exit status,
    output), the status None when it overran and its whole process group was stopped.
    An interruption of the caller stops the group too."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=seconds)
    except subprocess.TimeoutExpired:
        kill_group(proc)
        out, _ = proc.communicate()
        return None, out
    except BaseException:
        kill_group(proc)
        raise
    kill_group(proc)                     # anything it left running in its group
    return proc.returncode, out
