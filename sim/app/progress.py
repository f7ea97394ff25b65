"""Progress bars on a terminal (tqdm) for what the work reports through :mod:`planner.util.progress`.

The bars go to stderr, so that stdout keeps only the results, and only when stderr is a terminal: a
command whose stderr is a file or a pipe, run with ``--json`` or ``--quiet``, shows none
(:func:`wanted`). Each bar shows the count done out of the total, the rate, the elapsed time and the
remaining time; a task without a known total shows its count, rate and elapsed time. Tasks open inside
other tasks are drawn below them and removed when they end; the outermost one stays, with its final count
and time. A bar appears only once its task has run for :data:`DELAY_S`, so quick work shows nothing
(tqdm's ``TQDM_DELAY`` environment variable sets another delay).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from collections.abc import Iterator
from typing import IO, Any

from tqdm import tqdm

from planner.util.progress import Reporter, Task, reporting

__all__ = ["DELAY_S", "TerminalReporter", "progress_for", "wanted"]

DELAY_S = 0.5  # a task shows its bar once it has run this long
MIN_INTERVAL_S = 0.2  # at most five redraws a second
FALLBACK_SIZE = (100, 24)  # columns and lines assumed of a terminal that reports no size


class _Tqdm(tqdm):
    """tqdm, with a space between a number and its unit ("2.41 trials/s", "12.30 s/tasks", "71 iterations"),
    which tqdm writes together ("2.41trials/s")."""

    @staticmethod
    def format_meter(n: float, total: float | None, elapsed: float, **kwargs: Any) -> str:
        text = tqdm.format_meter(n, total, elapsed, **kwargs)
        unit = kwargs.get("unit") or "it"
        head, sep, stats = text.rpartition("[")
        if not sep:
            return text
        stats = stats.replace(f"s/{unit}", f" s/{unit}", 1) if f"s/{unit}" in stats else stats
        stats = stats.replace(f"{unit}/s", f" {unit}/s", 1)
        if not total and head.endswith(f"{unit} "):  # a count without a total: "12 iterations ["
            head = head[: -len(unit) - 1] + f" {unit} "
        return head + sep + stats


class _Bar:
    def __init__(self, bar: tqdm) -> None:
        self.bar = bar

    def update(self, n: int = 1) -> None:
        self.bar.update(n)

    def describe(self, text: str) -> None:
        """Set the status; redrawn at once (a long step between counts still shows its time) if the bar
        is showing and was not redrawn within the last :data:`MIN_INTERVAL_S`."""
        self.bar.set_postfix_str(text, refresh=False)
        now = time.time()  # tqdm's clock
        if now - self.bar.start_t >= self.bar.delay and now - self.bar.last_print_t >= self.bar.mininterval:
            self.bar.refresh()


class TerminalReporter:
    """A :class:`~planner.util.progress.Reporter` drawing a tqdm bar per open task on ``file`` (default:
    stderr), nested tasks below the outer ones; :meth:`note` prints a line above the bars."""

    def __init__(self, file: IO[str] | None = None) -> None:
        self.file = file if file is not None else sys.stderr
        self.depth = 0

    @contextlib.contextmanager
    def __call__(self, description: str, total: int | None, unit: str) -> Iterator[Task]:
        bar = _Tqdm(
            total=total,
            desc=description,
            unit=unit,
            file=self.file,
            leave=self.depth == 0,
            position=self.depth,
            **_timing(),
            **_size(self.file),
        )
        self.depth += 1
        try:
            yield _Bar(bar)
        finally:
            self.depth -= 1
            bar.close()

    def note(self, text: str) -> None:
        tqdm.write(text, file=self.file)


def _timing() -> dict[str, float]:
    """The delay before a bar shows and the least interval between redraws (s): :data:`DELAY_S` and
    :data:`MIN_INTERVAL_S`, or the seconds the user set in tqdm's own ``TQDM_DELAY`` and
    ``TQDM_MININTERVAL`` (read when the bar opens; a value that is not a number >= 0 is ignored)."""
    out = {}
    for key, default in (("delay", DELAY_S), ("mininterval", MIN_INTERVAL_S)):
        try:
            value = float(os.environ.get(f"TQDM_{key.upper()}", default))
        except ValueError:
            value = default
        out[key] = value if value >= 0 else default
    return out


def _size(file: IO[str]) -> dict[str, Any]:
    """tqdm's size options: follow the terminal's size as it changes, or :data:`FALLBACK_SIZE` for a
    terminal that reports none (a pseudo-terminal nobody sized, where tqdm would draw nothing)."""
    try:
        size = os.get_terminal_size(file.fileno())
    except (AttributeError, OSError, ValueError):
        size = os.terminal_size((0, 0))
    if size.columns > 0 and size.lines > 0:
        return {"dynamic_ncols": True}
    return {"ncols": FALLBACK_SIZE[0], "nrows": FALLBACK_SIZE[1]}


def wanted(args: argparse.Namespace, stream: IO[str] | None = None) -> bool:
    """Whether a command run with ``args`` shows progress: not with ``--json`` or ``--quiet``, and only when
    ``stream`` (default: stderr) is a terminal."""
    stream = stream if stream is not None else sys.stderr
    if getattr(args, "json", False) or getattr(args, "quiet", False):
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no stream, or a closed one
        return False


@contextlib.contextmanager
def progress_for(args: argparse.Namespace) -> Iterator[None]:
    """Show the progress of the work done inside the block as bars on stderr if :func:`wanted`."""
    reporter: Reporter | None = TerminalReporter() if wanted(args) else None
    with reporting(reporter):
        yield
