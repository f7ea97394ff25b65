"""The ``costaware`` command line: parse, call, print. One module per command group, each registering its
subcommands and holding their handlers (scenario, plan, simulate, cache, logs, reference, bench), on shared
argument helpers (args), output checks and atomic writes (files) and the two expected failures (errors);
:mod:`~sim.app.cli.main` builds the parser and maps every failure to one line and an exit code.

Every failure of the user's input is one line on stderr and exit code 2; nothing is half-written (outputs go
to a temporary name and are renamed), and every output is checked (its folder exists and is writable, the
name is not a directory) before any planning. Files the command writes get the user's umask.

Run as the command (the ``costaware`` script, ``python -m costaware`` or ``python -m sim.app.cli``), this
package first makes Ctrl-C and SIGTERM end the process at once with the command's one line and exit code while
the commands' modules (numpy, numba, MuJoCo, ...) are imported: nothing has been written yet, and a
KeyboardInterrupt raised inside an extension module's initialisation would print a traceback (or an
ImportError).
:func:`~sim.app.cli.main.main` then hands both signals to its own handling, which cleans up.
"""

import os
import signal
import sys
import threading


def _is_the_command() -> bool:
    """Whether this process is the ``costaware`` command, not a program that imports the package (nor a
    worker process, which imports its parent's main script under another name)."""
    if sys.argv[:1] == ["-m"]:  # python -m sim.app.cli, while the package is imported
        orig = list(getattr(sys, "orig_argv", []))
        return f"-m{__name__}" in orig or any(orig[i : i + 2] == ["-m", __name__] for i in range(len(orig)))
    main = sys.modules.get("__main__")
    if getattr(getattr(main, "__spec__", None), "name", None) == "costaware.__main__":  # python -m costaware
        return True
    script = getattr(main, "__file__", None) or ""
    return os.path.basename(script).removesuffix(".exe") == "costaware"


def _exit_at_once(signum: int, frame: object) -> None:
    os.write(2, f"costaware: {'terminated' if signum == signal.SIGTERM else 'interrupted'}\n".encode())
    os._exit(128 + signum)


if _is_the_command() and threading.current_thread() is threading.main_thread():
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # a background job keeps ignoring Ctrl-C
        signal.signal(signal.SIGINT, _exit_at_once)
    signal.signal(signal.SIGTERM, _exit_at_once)

from sim.app.cli.main import main  # noqa: E402 - after the signal handling above

__all__ = ["main"]
