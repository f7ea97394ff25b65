"""Recordings checked in Rerun's web viewer: ``rerun --serve-web FILE.rrd`` (the README's way to view a
recording on a remote machine) opened in headless Chromium, rendered with WebGL on SwiftShader (Chromium's
software GPU), screenshotted through the DevTools protocol and read by pixels. The recording, its layout
and the checks are those of :mod:`viewer_checks`, the same as the native viewer's (tests/test_viewer.py).

The browser is driven over ``--remote-debugging-pipe`` (JSON messages on file descriptors 3 and 4): no
driver or websocket package. The viewer loads its WebAssembly bundle and then streams the recording from the
server's gRPC proxy, so the screenshot is taken once the page shows the cost map and has stopped changing.

Skips (with the reason) only where the browser is missing, cannot start or cannot render (no WebGL2 and no
WebGPU); ``.ci/run`` installs ``chromium`` where it can.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import re
import select
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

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

__all__ = [  # the shared checks, collected here for the web viewer
    "test_cost_map_is_cheap_and_expensive_where_the_scenario_says",
    "test_map_is_square_and_framed",
    "test_nothing_at_the_map_centre_before_the_first_extension",
    "test_robot_and_path_at_the_end_of_the_execution",
    "test_start_goal_and_obstacle_are_where_they_belong",
]

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
BROWSER = next((path for name in BROWSERS if (path := shutil.which(name))), None)

pytestmark = [
    pytest.mark.slow,  # a software-rendered WebAssembly viewer, twice
    pytest.mark.skipif(
        BROWSER is None,
        reason=f"the web viewer test needs a browser: none of {', '.join(BROWSERS)} on PATH (apt-get install chromium)",
    ),
]
SERVER_TIMEOUT_S = 60  # for rerun --serve-web to say where it serves
RENDER_TIMEOUT_S = 300  # for the page to show the recording and settle
POLL_S = 2.0  # between screenshots while waiting
CALL_TIMEOUT_S = 120  # for one DevTools call (a screenshot of a software-rendered page is slow on a busy machine)
ANSI = re.compile(r"\x1b\[[0-9;]*m")  # rerun's log is coloured


# ------------------------------------------------------------------------------------------- the browser
class _BrowserGone(RuntimeError):
    """The browser closed its end of the DevTools pipe (it exited, or never started)."""


class _Browser:
    """Headless Chromium driven by the DevTools protocol over ``--remote-debugging-pipe``."""

    def __init__(self, exe: str, profile: Path) -> None:
        cmd_r, cmd_w = os.pipe()  # the browser reads commands on fd 3
        out_r, out_w = os.pipe()  # and writes replies and events on fd 4
        self._stderr = (profile / "browser.log").open("w")

        def fds() -> None:  # in the child, before exec: the pipe ends onto fds 3 and 4, via fds that are neither
            high = [fcntl.fcntl(fd, fcntl.F_DUPFD, 10) for fd in (cmd_r, out_w)]
            os.dup2(high[0], 3)
            os.dup2(high[1], 4)

        self.proc = subprocess.Popen(
            [
                exe,
                "--headless=new",
                "--remote-debugging-pipe",
                "--no-sandbox",  # as root (CI containers)
                "--use-gl=angle",
                "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader",  # WebGL on the software GPU
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--disable-crash-reporter",
                "--hide-scrollbars",
                "--mute-audio",
                f"--user-data-dir={profile}",
                f"--window-size={WINDOW[0]},{WINDOW[1]}",
                "about:blank",
            ],
            preexec_fn=fds,
            pass_fds=(3, 4),  # kept through the close of every other inherited fd, which follows fds()
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._stderr,
            start_new_session=True,  # its renderer and GPU processes form one group, ended with it
        )
        os.close(cmd_r)
        os.close(out_w)
        self._w, self._r = cmd_w, out_r
        self._buf = b""
        self._id = 0
        self.log = profile / "browser.log"

    def call(self, method: str, session: str | None = None, **params: Any) -> dict:
        """Send one DevTools command and return its result (events in between are dropped)."""
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if session is not None:
            msg["sessionId"] = session
        try:
            os.write(self._w, json.dumps(msg).encode() + b"\0")
        except BrokenPipeError:
            raise _BrowserGone(self._log_tail()) from None
        deadline = time.monotonic() + CALL_TIMEOUT_S
        while True:
            while b"\0" not in self._buf:
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([self._r], [], [], left)[0]:
                    raise TimeoutError(f"the browser did not answer {method} within {CALL_TIMEOUT_S} s")
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise _BrowserGone(self._log_tail())
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error'].get('message')}")
                return reply.get("result", {})

    def _log_tail(self) -> str:
        self._stderr.flush()
        lines = [ln for ln in self.log.read_text(errors="replace").splitlines() if ln.strip()]
        return lines[-1][:200] if lines else f"exit code {self.proc.poll()}"

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except (OSError, RuntimeError, TimeoutError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        try:  # the browser and what is left of its group (its crash handler outlives it)
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()
        os.close(self._w)
        os.close(self._r)
        self._stderr.close()


def _serve(rrd: Path) -> tuple[subprocess.Popen, str]:
    """``rerun --serve-web rrd`` on free loopback ports; the process and the viewer URL it prints (the web
    viewer's page with ``?url=`` of the gRPC proxy that serves the recording)."""
    exe = rerun_executable()
    if exe is None:
        pytest.skip("the web viewer cannot start: no rerun executable next to the interpreter or on PATH")
    cmd = [exe, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", "0", "--port", "0", str(rrd)]
    # its own process group: the rerun script on PATH starts the viewer binary as a child, which _stop ends too
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=rrd.parent, start_new_session=True
    )
    found: list[str] = []
    lines: list[str] = []

    def read() -> None:  # the log is read to its end, so that the server never blocks on a full pipe
        assert proc.stdout is not None
        for line in proc.stdout:
            line = ANSI.sub("", line)
            lines.append(line)
            m = re.search(r"connect at (http://\S+)", line)
            if m and not found:
                found.append(m.group(1))

    threading.Thread(target=read, daemon=True).start()
    deadline = time.monotonic() + SERVER_TIMEOUT_S
    while not found and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    if not found:
        _stop(proc)
        tail = "".join(lines[-5:])
        pytest.fail(f"rerun --serve-web printed no viewer address within {SERVER_TIMEOUT_S} s:\n{tail}")
    return proc, found[0]


def _stop(proc: subprocess.Popen) -> None:
    """End the server and every process of its group (the viewer binary under the rerun script)."""
    for sig, wait_s in ((signal.SIGTERM, 10), (signal.SIGKILL, None)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break  # the whole group is gone
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
        time.sleep(0.2)  # the group's other members end after their leader: look again
    proc.wait()


def _render(browser: _Browser, url: str, out: Path) -> None:
    """Open ``url`` in a new tab of ``browser`` at the test window's size (2 pixels per point) and write the
    screenshot to ``out`` once the page shows the cost map and two screenshots in a row are the same."""
    target = browser.call("Target.createTarget", url="about:blank")["targetId"]
    session = browser.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
    try:
        w, h = WINDOW
        browser.call(
            "Emulation.setDeviceMetricsOverride", session, width=w, height=h, deviceScaleFactor=2, mobile=False
        )
        probe = "!!document.createElement('canvas').getContext('webgl2') || !!navigator.gpu"
        can = browser.call("Runtime.evaluate", session, expression=probe, returnByValue=True)["result"]["value"]
        if not can:
            pytest.skip("the browser cannot render the web viewer here: neither WebGL2 nor WebGPU")
        browser.call("Page.navigate", session, url=url)
        deadline = time.monotonic() + RENDER_TIMEOUT_S
        last = b""
        while time.monotonic() < deadline:
            time.sleep(POLL_S)
            png = base64.b64decode(browser.call("Page.captureScreenshot", session, format="png")["data"])
            out.write_bytes(png)
            if png == last and find_map(load(out)) is not None:
                return
            last = png
        pytest.fail(f"the web viewer did not show {url} and settle within {RENDER_TIMEOUT_S} s (last: {out})")
    finally:
        browser.call("Target.closeTarget", targetId=target)


# ------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def screenshot(tmp_path_factory):
    """Render a recording in the web viewer (see :mod:`viewer_checks`): one browser for the module, one
    ``rerun --serve-web`` per recording."""
    assert BROWSER is not None  # else the module is skipped
    browser = _Browser(BROWSER, tmp_path_factory.mktemp("browser"))
    try:
        browser.call("Browser.getVersion")
    except (_BrowserGone, TimeoutError) as exc:
        browser.close()
        pytest.skip(f"the browser cannot start here: {exc}")

    def shoot(rrd: Path, out: Path) -> None:
        server, url = _serve(rrd)
        try:
            _render(browser, url, out)
        finally:
            _stop(server)

    yield shoot
    browser.close()
