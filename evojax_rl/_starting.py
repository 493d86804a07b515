"""Ctrl-C while ``evojax-rl`` starts: one line and exit code 130, not a traceback, and never lost.

Importing the package takes seconds (JAX, optax, flax), all before the command line's ``main`` can catch
anything: the console script that pip writes runs ``from evojax_rl.cli import main`` first, and
``python -m evojax_rl`` imports the package while it looks for ``__main__``. Python's own SIGINT handler
raises KeyboardInterrupt wherever the main thread is, which during these imports is often inside a callback
(JAX's garbage-collection hook, importlib's module-lock weakrefs), where Python prints "Exception ignored in
..." and carries on: the Ctrl-C is lost and the command runs anyway. So while the package imports on the command
line, :func:`guard` replaces that handler with one that prints :data:`LINE` and exits at once (nothing has run
yet: there is nothing to clean up), and a KeyboardInterrupt raised there all the same ends the same way.
Anywhere else (a script or notebook importing evojax_rl) nothing changes. This module imports nothing but the
standard library, so it is in place however early the Ctrl-C.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import threading

LINE = "evojax-rl: interrupted (Ctrl-C) while starting; nothing was run"
EXIT_CODE = 130

# The console script pip writes: bin/evojax-rl (evojax-rl.exe or evojax-rl-script.py on Windows).
_CONSOLE_SCRIPT = re.compile(r"evojax-rl(\.exe|-script\.pyw?)?")


def command_line_starting() -> bool:
    """Whether this process is ``evojax-rl`` or ``python -m evojax_rl`` importing its package: the console
    script's path is ``sys.argv[0]``, and while ``python -m`` looks for the module it is ``"-m"`` (Python's
    documented behaviour; the package imported then is the one ``-m`` runs, or its parent)."""
    first = sys.argv[0] if sys.argv else ""
    return first == "-m" or _CONSOLE_SCRIPT.fullmatch(os.path.basename(first)) is not None


def interrupted() -> SystemExit:
    """Prints :data:`LINE` to stderr and returns the SystemExit (code 130) to raise."""
    print(LINE, file=sys.stderr, flush=True)
    return SystemExit(EXIT_CODE)


def _exit_at_once(number, frame) -> None:
    os.write(2, (LINE + "\n").encode())     # not print: the handler may interrupt a write to sys.stderr
    os._exit(EXIT_CODE)


@contextlib.contextmanager
def guard(command_line: bool | None = None):
    """On the command line starting (``command_line``; default :func:`command_line_starting`), SIGINT exits at
    once with :data:`LINE` until the block ends, and a KeyboardInterrupt out of the block does the same;
    elsewhere, and where SIGINT is ignored (a background job), nothing changes."""
    if command_line is None:
        command_line = command_line_starting()
    if not command_line or threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is signal.SIG_IGN:
        previous = None
    else:
        signal.signal(signal.SIGINT, _exit_at_once)
    try:
        yield
    except KeyboardInterrupt:
        raise interrupted() from None
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
