"""The first thing `companion run` does: take SIGINT, SIGTERM and SIGHUP as a request to stop.

Imported by companion/__init__.py before anything else, so that the handlers are in place a few
milliseconds after the interpreter starts (before argparse, numpy, pymavlink, zenoh and every
open), and a stop signal at any moment ends the service with exit 0 instead of the default
action (SIGTERM and SIGHUP killed it during start-up) or a KeyboardInterrupt traceback. Only the
command itself installs them: the package imported by a program of its own changes nothing.
"""

import signal
import sys
import threading

STOP = threading.Event()  # set by a stop signal; companion.service.run's loop reads it
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def _is_companion_run(argv: list[str]) -> bool:
    """`companion run ...` or `python -m companion run ...` (--debug may come first)."""
    for i, word in enumerate(argv):
        if word == "-m" and argv[i + 1:i + 2] == ["companion"]:
            rest = argv[i + 2:]
            break
        if word.rsplit("/", 1)[-1] == "companion" and i > 0:
            rest = argv[i + 1:]
            break
    else:
        return False
    rest = [w for w in rest if w != "--debug"]
    return rest[:1] == ["run"]


def install() -> None:
    """Stop signals set STOP (main thread only; idempotent)."""
    if threading.current_thread() is threading.main_thread():
        for sig in STOP_SIGNALS:
            signal.signal(sig, lambda *_: STOP.set())


if _is_companion_run(list(getattr(sys, "orig_argv", ()))):
    install()
