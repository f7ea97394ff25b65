"""The ``costaware`` command line: parse, call, print. One module per command group, each registering its
subcommands and holding their handlers (scenario, plan, simulate, cache, logs, reference, bench), on shared
argument helpers (args), output checks and atomic writes (files) and the two expected failures (errors);
:mod:`~sim.app.cli.main` builds the parser and maps every failure to one line and an exit code.

Every failure of the user's input is one line on stderr and exit code 2; nothing is half-written (outputs go
to a temporary name and are renamed), and every output is checked (its folder exists and is writable, the
name is not a directory) before any planning. Files the command writes get the user's umask.
"""

from sim.app.cli.main import main

__all__ = ["main"]
