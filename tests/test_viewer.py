"""Recordings checked in Rerun's native viewer: render a real recording with ``rerun --screenshot-to`` under
Xvfb and read the pixels. The recording, its layout and the checks are those of
:mod:`viewer_checks` (shared with tests/test_web_viewer.py, the web viewer in a browser).

Skips (with the reason) only where the viewer cannot start: no ``xvfb-run`` or no Vulkan device (``.ci/run``
installs ``xvfb mesa-vulkan-drivers libvulkan1`` where it can).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest
from viewer_checks import (
    WINDOW,
    find_map,
    load,
    rerun_executable,
    test_cost_map_is_cheap_and_expensive_where_the_scenario_says,
    test_map_is_square_and_framed,
    test_nothing_at_the_map_centre_before_the_first_extension,
    test_robot_and_path_at_the_end_of_the_execution,
    test_start_goal_and_obstacle_are_where_they_belong,
)

__all__ = [  # the shared checks, collected here for the native viewer
    "test_cost_map_is_cheap_and_expensive_where_the_scenario_says",
    "test_map_is_square_and_framed",
    "test_nothing_at_the_map_centre_before_the_first_extension",
    "test_robot_and_path_at_the_end_of_the_execution",
    "test_start_goal_and_obstacle_are_where_they_belong",
]

TIMEOUT_S = 240
ATTEMPTS = 3

pytestmark = pytest.mark.slow  # two viewer launches: about a minute on a loaded 2-core machine

# Reasons the viewer could not start on this machine (then the test skips): no X server, no Vulkan device.
_NO_VIEWER = (
    "Failed to create surface",
    "No graphics adapter",
    "No suitable graphics adapter",
    "Failed to find an appropriate adapter",
    "xvfb-run: error",
    "Xvfb failed to start",
    "cannot open display",
)


def _screenshot(rrd: Path, out: Path) -> None:
    """Render ``rrd`` in the native viewer under Xvfb; skip if it cannot start."""
    xvfb, viewer = shutil.which("xvfb-run"), rerun_executable()
    if xvfb is None:
        pytest.skip("the viewer cannot start: xvfb-run is not installed (apt-get install xvfb)")
    if viewer is None:
        pytest.skip("the viewer cannot start: no rerun executable next to the interpreter or on PATH")
    w, h = WINDOW
    cmd = [
        xvfb,
        "-a",
        "-s",
        f"-screen 0 {w}x{h}x24",
        viewer,
        "--bind",
        "127.0.0.1",
        "--port",
        "auto",
        "--renderer",
        "vulkan",
        "--window-size",
        f"{w}x{h}",
        "--screenshot-to",
        str(out),
        str(rrd),
    ]
    log = ""
    for _ in range(ATTEMPTS):  # the first frame of a software renderer is sometimes empty: try again
        out.unlink(missing_ok=True)
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S, cwd=out.parent)
        except subprocess.TimeoutExpired:
            log = f"no screenshot within {TIMEOUT_S} s"
            continue
        log = proc.stdout + proc.stderr
        if out.exists() and find_map(load(out)) is not None:
            return
        if proc.returncode != 0 and any(reason in log for reason in _NO_VIEWER):
            plain = re.sub(r"\x1b\[[0-9;]*m", "", log)  # the viewer's log is coloured
            reason = next(r for r in _NO_VIEWER if r in plain)
            line = next(ln for ln in plain.splitlines() if reason in ln)
            pytest.skip(
                f"the viewer cannot start here (no display or no Vulkan device): {line[line.index(reason) :][:160]}"
            )
    tail = "\n".join(log.strip().splitlines()[-5:])
    pytest.fail(f"no usable screenshot of {rrd.name} after {ATTEMPTS} attempts:\n{tail}")


@pytest.fixture(scope="module")
def screenshot():
    """Render a recording in the native viewer (see :mod:`viewer_checks`)."""
    return _screenshot
