"""The chainsym command line: a thin layer over the library.

Every error a user can cause is printed as one line, ``chainsym: <kind>: ... (fix: ...)``,
with a distinct exit status (2 spec, 3 simulation, 4 build, 5 output; 130/143 on
SIGINT/SIGTERM; 1 an internal error); ``--debug`` shows the traceback. The commands live in
``derivation`` (check, show, latex), ``build`` (generate, doctor, prune), ``run``
(simulate) and ``sweep`` (sweep, on Dask); ``parser`` builds the argument parser.
"""

from __future__ import annotations

import os
import sys
import traceback
import warnings

from ..errors import BuildError, ChainsymError
from .parser import build_parser

__all__ = ["main", "build_parser"]


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """chainsym's own warnings (ChainsymWarning) as the CLI prints its checks' warnings:
    ``warning: ...`` on one line of stderr; others as Python shows them."""
    from ..errors import ChainsymWarning
    if issubclass(category, ChainsymWarning):
        print(f"warning: {message}", file=sys.stderr if file is None else file)
    else:
        _python_show(message, category, filename, lineno, file, line)


_python_show = warnings.showwarning


def main(argv: list[str] | None = None) -> int:
    for stream in (sys.stdout, sys.stderr):  # a path that is not UTF-8 prints as \xff
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):   # a replaced or closed stream
            pass
    warnings.showwarning = _show_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    args.debug = bool(getattr(args, "debug", False))
    try:
        return int(args.func(args) or 0)
    except ChainsymError as exc:
        if args.debug:
            traceback.print_exc()
        shown: ChainsymError = exc
        if isinstance(exc, BuildError) and exc.source_dir:
            # one line: the failure, where the source is kept, and what to do
            hint = exc.hint or ""
            if not args.debug:
                hint = "run with --debug for the command and the compiler output" + \
                    ("; " + hint if hint else "")
            shown = BuildError(f"{exc.message}; source kept in {exc.source_dir}", hint)
        print(f"chainsym: {exc.kind}: {shown}", file=sys.stderr)
        if args.debug and isinstance(exc, BuildError) and exc.details():
            print(exc.details(), file=sys.stderr)
        return exc.exit_status
    except KeyboardInterrupt:
        print("chainsym: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:                 # e.g. `chainsym show ... | head`
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 0
    except Exception as exc:  # an internal error: short message, traceback with --debug
        if args.debug:
            traceback.print_exc()
        print(f"chainsym: internal error: {type(exc).__name__}: {exc} (run with --debug for "
              "the traceback and report it)", file=sys.stderr)
        return 1

