"""Error types and their exit statuses.

Every error a user can cause is one of these; the CLI prints ``str(err)`` on one line and
exits with ``err.exit_status``. A traceback is shown only with ``--debug``.
"""

from __future__ import annotations


class ChainsymError(Exception):
    """Base class: one-line message plus an optional fix."""

    exit_status = 1
    kind = "error"

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        text = self.message
        if self.hint:
            text += f" (fix: {self.hint})"
        return " ".join(text.split())


class SpecError(ChainsymError):
    """The spec is invalid. ``path`` is the YAML path (e.g. ``model.kinematics.X``)."""

    exit_status = 2
    kind = "spec error"

    def __init__(self, path: str, message: str, hint: str | None = None, line: int | None = None):
        super().__init__(message, hint)
        self.path = path or "<top>"
        self.line = line

    def __str__(self) -> str:
        where = self.path if self.line is None else f"{self.path} (line {self.line})"
        return " ".join(f"{where}: {super().__str__()}".split())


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
    """The simulation stopped (non-finite state, singular matrix, interruption)."""

    exit_status = 3
    kind = "simulation error"


class OutputError(ChainsymError):
    """Results could not be written."""

    exit_status = 5
    kind = "output error"


class Interruption(ChainsymError):
    """SIGINT or SIGTERM stopped the command; the message says what was kept."""

    kind = "interrupted"

    def __init__(self, signame: str, message: str, hint: str | None = None):
        super().__init__(message, hint)
        self.signame = signame
        self.exit_status = 143 if signame == "SIGTERM" else 130
