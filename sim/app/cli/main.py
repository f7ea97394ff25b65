"""The entry point: build the parser from every command group, run the chosen handler, and turn each way a
command can fail into one line on stderr and an exit code: 2 for a bad input or an output that cannot be
written (a full disk, a folder another command holds, a cluster that does not answer), 1 for no plan or no
memory, 130 for Ctrl-C and 143 for SIGTERM (both after the same cleanup)."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import warnings
from collections.abc import Sequence

from planner.util.distribution import DISTRIBUTION, version
from sim.app.cli import bench, cache, logs, plan, planners, reference, scenario, simulate, validate
from sim.app.cli.args import Parser
from sim.app.cli.errors import EXIT_USAGE, NoPlanError, UsageError
from sim.app.progress import progress_for

__all__ = ["build_parser", "main"]

# in the order ``--help`` lists them
GROUPS = (scenario, plan, simulate, validate, cache, logs, reference, bench, planners)


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, ``kill``), handled like Ctrl-C so that nothing is left half-written."""


def _on_sigterm(signum, frame) -> None:
    raise Terminated


def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="costaware", description="Cost-aware motion planning (Suh & Oh), MuJoCo execution, Rerun recordings."
    )
    p.add_argument("--version", action="version", version=f"{DISTRIBUTION} {version()}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for group in GROUPS:
        group.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``costaware`` with ``argv`` (default: the process's arguments); returns the exit code."""
    from planner.maps.cache import CacheConfigError
    from planner.model.scenario import ScenarioError

    console = argv is None  # run as the costaware command, not called from Python
    if console:  # rerun's Rust logger would add its own lines for failures reported here in one (RUST_LOG=warn)
        os.environ.setdefault("RUST_LOG", "off")
        warnings.showwarning = _warning_line
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if console and threading.current_thread() is threading.main_thread():
            # from here on Ctrl-C and SIGTERM unwind (cleaning up) to the except clauses below; until here they
            # ended the process at once (sim.app.cli, while the modules were imported)
            if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:  # a background job keeps ignoring Ctrl-C
                signal.signal(signal.SIGINT, signal.default_int_handler)
            signal.signal(signal.SIGTERM, _on_sigterm)
        with warnings.catch_warnings():
            warnings.showwarning = _warning_line
            if argv[:2] == ["sim", "model"]:
                args = simulate.model_parser().parse_args(argv[2:])
            else:
                args = build_parser().parse_args(argv)
            with progress_for(args):
                return args.func(args)
    except (UsageError, ScenarioError, CacheConfigError) as exc:
        print(f"costaware: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except NoPlanError as exc:
        print(f"costaware: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # the file system or the network failed the command (ENOSPC, a busy folder, ...)
        print(f"costaware: error: {_os_error_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError as exc:
        print(
            f"costaware: out of memory{': ' + str(exc) if str(exc) else ''} (see the [limits] table of the README)",
            file=sys.stderr,
        )
        return 1
    except KeyboardInterrupt as exc:
        return _interrupted(exc, console)
    except SystemError as exc:
        # A signal that arrives while a compiled (numba) function runs surfaces as a SystemError ("returned a
        # result with an exception set") whose cause is the KeyboardInterrupt / Terminated the handler raised.
        cause: BaseException | None = exc
        while cause is not None and not isinstance(cause, KeyboardInterrupt):
            cause = cause.__cause__ or cause.__context__
        if cause is None:
            raise
        return _interrupted(cause, console)


def _warning_line(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning is one line on stderr, like an error (e.g. a damaged cache entry that is rebuilt)."""
    print(f"costaware: warning: {(str(message).splitlines() or [''])[0]}", file=sys.stderr)


def _os_error_line(exc: OSError) -> str:
    """One line for an OSError: ``FILE: what went wrong`` (the file when it has one)."""
    text = exc.strerror or (str(exc).splitlines() or [type(exc).__name__])[0]
    return f"{exc.filename}: {text}" if exc.filename else text


def _interrupted(exc: KeyboardInterrupt, console: bool) -> int:
    """Ctrl-C (exit 130) or SIGTERM (143), after the cleanup the unwinding did: one line on stderr."""
    terminated = isinstance(exc, Terminated)
    print(f"costaware: {'terminated' if terminated else 'interrupted'}", file=sys.stderr)
    code = 128 + (signal.SIGTERM if terminated else signal.SIGINT)
    if console:  # everything is cleaned up by now; skip the interpreter's slow teardown of big modules
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code
