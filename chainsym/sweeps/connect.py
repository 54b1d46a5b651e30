"""Reaching a Dask scheduler given by address, within a time limit."""

from __future__ import annotations

from ..errors import SpecError
from ..tools import seconds_from

#: seconds the connection to a --scheduler (its handshake included) may take
#: (CHAINSYM_SCHEDULER_TIMEOUT overrides)
CONNECT_TIMEOUT = 10.0


def connect(address: str):
    """A Dask client of the scheduler at ``address``, or a SpecError within the timeout: the
    connection runs in a thread that is abandoned when it overruns (a server that accepts
    and never answers would hold Dask's handshake forever), and whatever the far end sends
    that is not Dask's protocol is reported, not raised."""
    import threading
    try:
        from dask.distributed import Client
    except ImportError:
        raise SpecError("--scheduler", "Dask is not installed",
                        "pip install 'dask[distributed]'") from None
    timeout = seconds_from("CHAINSYM_SCHEDULER_TIMEOUT", CONNECT_TIMEOUT, _VariableError)
    box: dict = {}

    def connect():
        try:
            box["client"] = Client(address, timeout=timeout)
        except BaseException as exc:          # noqa: BLE001 - reported below
            box["error"] = exc

    worker = threading.Thread(target=connect, name="chainsym-connect", daemon=True)
    worker.start()
    worker.join(timeout + 2.0)
    hint = ("start one with `dask scheduler` and give its tcp:// address, or use "
            "--scheduler local")
    if worker.is_alive():
        raise SpecError("--scheduler", f"the scheduler at {address[:100]} did not answer "
                        f"within {timeout:g} s (CHAINSYM_SCHEDULER_TIMEOUT)", hint)
    exc = box.get("error")
    if exc is not None:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if isinstance(exc, MemoryError):
            text = "it does not speak Dask's protocol"
        raise SpecError("--scheduler", f"cannot reach the scheduler at {address[:100]}: "
                        f"{text[:200]}", hint) from None
    return box["client"]


class _VariableError(SpecError):
    """A bad CHAINSYM_SCHEDULER_TIMEOUT, reported under the variable's name."""

    def __init__(self, message: str, hint: str | None = None):
        super().__init__("CHAINSYM_SCHEDULER_TIMEOUT", message, hint)
