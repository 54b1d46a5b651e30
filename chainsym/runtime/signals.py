"""SIGINT and SIGTERM as recorded events instead of asynchronous exceptions.

While a ``SignalLatch`` is active, SIGINT (Ctrl-C) and SIGTERM only record their arrival;
the code that holds the latch looks at ``pending`` at points where stopping is safe: between
two engine calls of a run, or after the results have been written. Nested latches share one
record, so a signal that arrives while results are written is seen by whoever writes them.

A signal that is ignored when the latch starts (SIGINT in a background job) stays ignored.
When the outermost latch ends with a signal nobody took, the signal is delivered again with
the previous handlers restored, so a library caller still gets its KeyboardInterrupt (or
its process ends on SIGTERM) once the protected work has finished.
"""

from __future__ import annotations

import signal
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: exit statuses of the command line after a signal
EXIT_STATUS = {"SIGINT": 130, "SIGTERM": 143}


class SignalLatch:
    _stack: list["SignalLatch"] = []

    def __init__(self) -> None:
        self._received: list[int] = []
        self._old: dict[int, object] = {}
        self._installed = False

    def __enter__(self) -> "SignalLatch":
        if SignalLatch._stack:
            self._received = SignalLatch._stack[-1]._received      # one shared record
        if threading.current_thread() is threading.main_thread():
            for sig in SIGNALS:
                try:
                    if signal.getsignal(sig) == signal.SIG_IGN:
                        continue                   # ignored (a background job): stays so
                    self._old[sig] = signal.signal(sig, self._handler)
                except (ValueError, OSError):      # e.g. an embedding without signals
                    pass
            self._installed = bool(self._old)
        SignalLatch._stack.append(self)
        return self

    def _handler(self, signum, frame) -> None:
        self._received.append(signum)

    def __exit__(self, exc_type, exc, tb) -> None:
        SignalLatch._stack.remove(self)
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()
        if not SignalLatch._stack and self._received and exc_type is None and self._installed:
            sig = self._received[0]
            self._received.clear()
            signal.raise_signal(sig)

    @property
    def pending(self) -> str | None:
        """The name of the first signal received and not yet taken, or None."""
        return signal.Signals(self._received[0]).name if self._received else None

    def take(self) -> str | None:
        """The first signal received (its name), marking every received signal as handled."""
        name = self.pending
        self._received.clear()
        return name
