"""Entry point of the ``quatbatch`` command, a top-level module on purpose.

``import quatbatch`` imports torch and Warp, which takes a second or more. A console script that
imported ``quatbatch.cli`` itself would meet a Ctrl-C in that second at its import statement,
before any of quatbatch's code runs, and print a 20-40 line traceback. This module imports only
what Python has already imported at start-up; it imports the command inside :func:`main`, where a
Ctrl-C ends it with one line and status 130. (Other signals during that second end the process
at their default action: no output file exists yet, so there is nothing to clean up.)
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Sequence

_STOPPED = "quatbatch: stopped by SIGINT while starting; nothing was written"


def _import_command():
    from quatbatch import cli

    return cli


def main(argv: Sequence[str] | None = None) -> int:
    """Import and run the ``quatbatch`` command line (:func:`quatbatch.cli.main`).

    Returns:
        Its exit status; 130 when Ctrl-C comes while it imports.
    """
    interrupted: list[int] = []

    def on_sigint(signum, frame):
        interrupted.append(signum)
        raise KeyboardInterrupt

    # Only where SIGINT has Python's own handler: an ignored SIGINT (a background job) stays ignored.
    ours = threading.current_thread() is threading.main_thread() and (
        signal.getsignal(signal.SIGINT) is signal.default_int_handler
    )
    previous = signal.signal(signal.SIGINT, on_sigint) if ours else None
    try:
        cli = _import_command()
    except KeyboardInterrupt:
        interrupted.append(signal.SIGINT)
    finally:
        if ours:
            signal.signal(signal.SIGINT, previous)
    # also when the import went on: torch's C code imports numpy and clears any error it raises,
    # a KeyboardInterrupt included, so a Ctrl-C at that moment would otherwise be lost
    if interrupted:
        print(_STOPPED, file=sys.stderr, flush=True)
        return 128 + signal.SIGINT
    return cli.main(argv)


if __name__ == "__main__":
    sys.exit(main())
