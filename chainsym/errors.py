"""Error types and their exit statuses.

Every error a user can cause is one of these; the CLI prints ``str(err)`` on one line and
exits with ``err.exit_status``. A traceback is shown only with ``--debug``. A message, hint
or path over ``MAX_SHOWN`` characters (e.g. one quoting a derived expression) shows its first
``KEEP_SHOWN`` characters and a count of the rest.
"""

from __future__ import annotations

#: Longest message, hint and YAML path shown; longer ones are cut and the rest counted.
MAX_SHOWN = 400
KEEP_SHOWN = 300


def _cap(text: str) -> str:
    """``text`` on one line, cut after ``KEEP_SHOWN`` characters when over ``MAX_SHOWN``."""
    text = " ".join(text.split())
    if len(text) <= MAX_SHOWN:
        return text
    return f"{text[:KEEP_SHOWN]}... ({len(text) - KEEP_SHOWN:,} more characters)"


class ChainsymError(Exception):
    """Base class: one-line message plus an optional fix."""

    exit_status = 1
    kind = "error"

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        text = _cap(self.message)
        if self.hint:
            text += f" (fix: {_cap(self.hint)})"
        return text


class SpecError(ChainsymError):
    """The spec is invalid. ``path`` is the YAML path (e.g. ``model.kinematics.X``)."""

    exit_status = 2
    kind = "spec error"

    def __init__(self, path: str, message: str, hint: str | None = None, line: int | None = None):
        super().__init__(message, hint)
        self.path = path or "<top>"
        self.line = line

    def __str__(self) -> str:
        path = _cap(self.path)
        where = path if self.line is None else f"{path} (line {self.line})"
        return f"{where}: {super().__str__()}"


class BuildError(ChainsymError):
    """Code generation or compilation failed."""

    exit_status = 4
    kind = "build error"

    def __init__(self, message: str, hint: str | None = None, command: str | None = None,
                 log_tail: str | None = None, source_dir: str | None = None):
        super().__init__(message, hint)
        self.command = command
        self.log_tail = log_tail
        self.source_dir = source_dir

    def details(self) -> str:
        parts = []
        if self.command:
            parts.append(f"command: {self.command}")
        if self.source_dir:
            parts.append(f"source kept in: {self.source_dir}")
        if self.log_tail:
            parts.append("compiler output (tail):\n" + self.log_tail)
        return "\n".join(parts)


class SimulationError(ChainsymError):
    """The simulation stopped (non-finite state, singular matrix, a step too large for the
    closed loop). ``result`` is the partial result when the API raised it for a run that
    did not complete (``chainsym.simulate``), else None."""

    exit_status = 3
    kind = "simulation error"
    result = None


class ChainsymWarning(UserWarning):
    """A check's warning (stiffness, transient, unused setting), issued through Python's
    ``warnings`` by the API besides being kept in the result."""


class OutputError(ChainsymError):
    """Results could not be written."""

    exit_status = 5
    kind = "output error"


class Interruption(ChainsymError):
    """SIGINT or SIGTERM stopped the command; the message says what was kept."""

    kind = "interrupted"
    result = None

    def __init__(self, signame: str, message: str, hint: str | None = None):
        super().__init__(message, hint)
        self.signame = signame
        self.exit_status = 143 if signame == "SIGTERM" else 130
