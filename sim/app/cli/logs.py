"""``costaware logs``: list the recordings in a folder, show what one holds, or draw it as a picture, all
without a viewer."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from sim.app.cli.args import Parser
from sim.app.cli.errors import UsageError
from sim.app.cli.files import atomic_write, check_input, check_output

__all__ = ["cmd_logs_list", "cmd_logs_plot", "cmd_logs_show", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    lg = sub.add_parser("logs", help="inspect recordings headless")
    lgs = lg.add_subparsers(dest="action", required=True, parser_class=Parser)
    a = lgs.add_parser("list", help="recordings in a folder")
    a.add_argument("dir", nargs="?", default="logs")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_logs_list)
    a = lgs.add_parser("show", help="entities, time ranges and summary of one recording")
    a.add_argument("file")
    a.add_argument("--json", action="store_true")
    a.set_defaults(func=cmd_logs_show)
    a = lgs.add_parser("plot", help="a picture of one recording (map, tree, paths, tracking error), no viewer")
    a.add_argument("file")
    a.add_argument("--out", required=True, help="picture to write (.png, .pdf or .svg)")
    a.set_defaults(func=cmd_logs_plot)


def cmd_logs_list(args: argparse.Namespace) -> int:
    from sim.recording.logs import format_list, list_recordings

    folder = check_input(args.dir, folder=True)
    rows = list_recordings(folder)
    print(json.dumps(rows) if args.json else format_list(rows))
    return 0


def cmd_logs_show(args: argparse.Namespace) -> int:
    from sim.recording.logs import RecordingReadError, format_show, show_recording

    check_input(args.file)
    try:
        info = show_recording(args.file)
    except RecordingReadError as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(info) if args.json else format_show(info))
    return 0


def cmd_logs_plot(args: argparse.Namespace) -> int:
    from sim.recording.logs import RecordingReadError
    from sim.recording.plot import PLOT_FORMATS, PlotError, plot_recording

    out = Path(args.out)
    fmt = out.suffix.lower().lstrip(".")
    if fmt not in PLOT_FORMATS:
        raise UsageError(
            f"--out {out}: unknown picture format {out.suffix or '(none)'!r} (use .{', .'.join(PLOT_FORMATS)})"
        )
    check_output(out, "--out")
    check_input(args.file)
    try:
        fig = plot_recording(args.file)
        atomic_write(out, lambda fh: fig.savefig(fh, format=fmt), mode="wb")
    except (RecordingReadError, PlotError) as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write the picture: {exc.strerror or exc}") from None
    print(f"wrote {out}")
    return 0
