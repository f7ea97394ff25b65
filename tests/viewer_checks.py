"""What the real-viewer tests share (tests/test_viewer.py: Rerun's native viewer; tests/test_web_viewer.py: the
web viewer of ``rerun --serve-web`` in a browser): the recording they render, its test layout, reading the
screenshot's pixels, and the checks themselves.

The scenario has a deliberately asymmetric cost map (cheap top-left corner, expensive top-right corner, the
bottom corners in between: no mirror or rotation of the square maps it onto itself), start and goal in known
corners and one obstacle off-centre. ``costaware sim`` plans, executes and records it; the tests then write
the same run again with another layout: the recording's own map view (:func:`sim.recording.blueprint.map_view`,
the camera and contents users get) between two text views, with the time panel set where the check needs it.
The data are what users see; the layout keeps the pointer of a virtual display and the viewer's start-up
notices on the text views, off the map (a blueprint passed as a separate ``.rbl`` file races with the
recording's own and does not always win).

The fixtures are a plugin of the test suite (tests/conftest.py), so the recording is made once per session.
A test module imports the ``test_*`` checks from here and defines one module-scoped fixture, ``screenshot``:
a callable ``(rrd, png)`` that renders the recording ``rrd`` in its viewer and writes the screenshot ``png``
(2 pixels per point of a 1600 x 900 point window), or skips with the reason. The checks run on
:class:`Frame`, the world-to-pixel mapping read off the screenshot.
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

WINDOW = (1600, 900)  # logical points; the screenshots are taken at 2 pixels per point
START = (-14.0, -13.0, 0.0)
GOAL = (14.0, -13.0)
OBSTACLE = (6.0, 8.0, 2.5)  # x, y, radius (m)

SCENARIO_TOML = """name = "viewer-asymmetric"
description = "viewer test: cheap top-left corner, expensive top-right corner"
[workspace]
xmin = -20.0
xmax = 20.0
ymin = -20.0
ymax = 20.0
[start]
x = {sx}
y = {sy}
theta = {sth}
[goal]
x = {gx}
y = {gy}
radius = 1.5
[costmap]
source = "raster"
file = "asym.npy"
interpolation = "bilinear"
normalize = false
[[obstacles]]
type = "circle"
x = {ox}
y = {oy}
radius = {orad}
"""


def rerun_executable() -> str | None:
    """The ``rerun`` of this interpreter's environment (rerun-sdk's), else the one on PATH, else None."""
    local = Path(sys.executable).with_name("rerun")
    return str(local) if local.exists() else shutil.which("rerun")


def rewrite(recorded: dict, path: Path, timeline: str, play_state: str) -> Path:
    """The recorded run written again to ``path`` with the test layout (same data, same map view)."""
    import rerun.blueprint as rrb

    from sim.recording import record
    from sim.recording.blueprint import map_view

    def layout(scenario, **_):
        return rrb.Blueprint(
            # The map in the middle: the virtual display's pointer rests at a quarter of the window's width and
            # height (Xvfb's centre at 2 pixels per point), on the legend; the viewer's start-up notices
            # (software renderer, running in a container) stack up in the top-right corner, on the summary.
            rrb.Horizontal(
                rrb.TextDocumentView(origin="/info/legend", name="Legend"),
                map_view(scenario),
                rrb.TextDocumentView(origin="/info/summary_text", name="Summary"),
                column_shares=[1.0, 1.5, 0.8],
            ),
            rrb.BlueprintPanel(state="collapsed"),
            rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state="collapsed", timeline=timeline, play_state=play_state),
        )

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(record, "blueprint", layout)
        record.write_recording(path, *recorded["args"], **recorded["kwargs"])
    return path


# ------------------------------------------------------------------------------------------- reading pixels
def load(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.int16)


def viridis_lut() -> np.ndarray:
    from matplotlib import colormaps

    return np.round(colormaps["viridis"](np.linspace(0.0, 1.0, 256))[:, :3] * 255.0)


def decode(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(value in [0, 1] of the nearest Viridis colour, RGB distance to it) for colours (..., 3)."""
    from scipy.spatial import cKDTree

    flat = rgb.reshape(-1, 3).astype(float)
    dist, idx = cKDTree(viridis_lut()).query(flat)
    return (idx / 255.0).reshape(rgb.shape[:-1]), dist.reshape(rgb.shape[:-1])


VIRIDIS_TOL = 14.0  # RGB distance under which a pixel is taken as cost-map colour


def find_map(img: np.ndarray) -> tuple[float, float, float, float] | None:
    """Pixel box (left, top, right, bottom) of the largest Viridis-coloured region: the cost map (the colour
    bar beside it is a separate, narrower region). None if there is no sizeable one (empty frame)."""
    from scipy import ndimage

    step = 4
    small = img[::step, ::step]
    _, dist = decode(small)
    labels, n = ndimage.label(dist < VIRIDIS_TOL)
    if n == 0:
        return None
    sizes = ndimage.sum(np.ones_like(labels), labels, index=np.arange(1, n + 1))
    k = int(np.argmax(sizes)) + 1
    ys, xs = np.nonzero(labels == k)
    box = (xs.min() * step, ys.min() * step, (xs.max() + 1) * step, (ys.max() + 1) * step)
    if min(box[2] - box[0], box[3] - box[1]) < 0.2 * img.shape[0]:
        return None
    return box


class Frame:
    """World (m) <-> pixel mapping of the top-down map view, from the cost map's box in the screenshot
    (the camera looks straight down, so the map plane maps to the image by a scale and a shift)."""

    def __init__(self, img: np.ndarray, extent: tuple[float, float, float, float]) -> None:
        self.img = img
        box = find_map(img)
        assert box is not None, "no cost map in the screenshot"
        self.left, self.top, self.right, self.bottom = box
        self.xmin, self.xmax, self.ymin, self.ymax = extent
        self.px_per_m = (self.right - self.left) / (self.xmax - self.xmin)

    def pixel(self, x: float, y: float) -> tuple[float, float]:
        """Column, row of world point (x, y), assuming +x right and +y up."""
        u = self.left + (x - self.xmin) / (self.xmax - self.xmin) * (self.right - self.left)
        v = self.top + (self.ymax - y) / (self.ymax - self.ymin) * (self.bottom - self.top)
        return u, v

    def patch(self, x: float, y: float, radius_m: float) -> np.ndarray:
        """The pixels within ``radius_m`` of (x, y), as (N, 3)."""
        u, v = self.pixel(x, y)
        r = radius_m * self.px_per_m
        rows, cols = np.mgrid[int(v - r) : int(v + r) + 1, int(u - r) : int(u + r) + 1]
        inside = (rows - v) ** 2 + (cols - u) ** 2 <= r * r
        rows, cols = rows[inside], cols[inside]
        ok = (rows >= 0) & (rows < self.img.shape[0]) & (cols >= 0) & (cols < self.img.shape[1])
        return self.img[rows[ok], cols[ok]]

    def colour_centroid(self, mask_fn, x: float, y: float, radius_m: float) -> tuple[int, tuple[float, float]]:
        """(number of pixels with mask_fn true within radius_m of (x, y), their centroid in m)."""
        u, v = self.pixel(x, y)
        r = radius_m * self.px_per_m
        r0, r1 = max(int(v - r), 0), min(int(v + r) + 1, self.img.shape[0])
        c0, c1 = max(int(u - r), 0), min(int(u + r) + 1, self.img.shape[1])
        sub = self.img[r0:r1, c0:c1]
        rows, cols = np.nonzero(mask_fn(sub))
        if rows.size == 0:
            return 0, (math.nan, math.nan)
        cu, cv = cols.mean() + c0, rows.mean() + r0
        cx = self.xmin + (cu - self.left) / (self.right - self.left) * (self.xmax - self.xmin)
        cy = self.ymax - (cv - self.top) / (self.bottom - self.top) * (self.ymax - self.ymin)
        return int(rows.size), (float(cx), float(cy))


def is_start(p: np.ndarray) -> np.ndarray:  # the start marker's blue, shaded
    r, g, b = p[..., 0], p[..., 1], p[..., 2]
    return (b > 170) & (b - r > 140) & (g < 200)


def is_goal(p: np.ndarray) -> np.ndarray:  # the goal's red
    r, g, b = p[..., 0], p[..., 1], p[..., 2]
    return (r > 170) & (r - g > 120) & (r - b > 120) & (np.abs(g - b) < 60)


def is_robot(p: np.ndarray) -> np.ndarray:  # the robot marker's magenta
    r, g, b = p[..., 0], p[..., 1], p[..., 2]
    return (r > 150) & (b > 150) & (g < 110)


def is_obstacle(p: np.ndarray) -> np.ndarray:  # the obstacles' brown, lit from above
    r, g, b = p[..., 0], p[..., 1], p[..., 2]
    return (r > g + 20) & (g > b) & (r < 220) & (r > 60)


def _near_marker(x: float, y: float) -> bool:
    """Whether (x, y) (m) lies on the start or goal marker or on its label (a box of fixed screen size centred
    below the marker: about 7 m x 2 m at this layout's zoom, its top 1.5 m under the marker)."""
    for mx, my in (START[:2], GOAL):
        if math.hypot(x - mx, y - my) <= 4 or (abs(x - mx) <= 4.5 and my - 5 <= y <= my):
            return True
    return False


# ------------------------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """The asymmetric scenario planned with CE-RRT and executed, recorded by ``costaware sim``."""
    from planner.model.scenario import load_scenario
    from sim.app.cli import main
    from sim.recording import logs, record

    folder = tmp_path_factory.mktemp("viewer")
    # grid[iy, ix] with iy = 0 at y_min: bottom row 0.5 0.5, top row 0 (cheap, left) and 1 (expensive, right)
    np.save(folder / "asym.npy", np.array([[0.5, 0.5], [0.0, 1.0]]))
    toml = folder / "asym.toml"
    toml.write_text(
        SCENARIO_TOML.format(
            sx=START[0],
            sy=START[1],
            sth=START[2],
            gx=GOAL[0],
            gy=GOAL[1],
            ox=OBSTACLE[0],
            oy=OBSTACLE[1],
            orad=OBSTACLE[2],
        )
    )
    rrd = folder / "run.rrd"
    calls = []
    write = record.write_recording

    def keep(*args, **kwargs):  # what the command line records, to write it again with the test layout
        calls.append((args[1:], kwargs))
        return write(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(record, "write_recording", keep)
        code = main(["sim", str(toml), "--planner", "ce-rrt", "--runs", "1", "--seed", "0", "--rrd", str(rrd)])
    assert code in (0, 1) and rrd.exists() and len(calls) == 1  # 1: missed the goal; the recording shows it
    sc = load_scenario(toml)
    store = logs.open_store(rrd)
    _, plan = logs.read_line_strips(store, "/world/plan/path")
    _, pose, _ = logs.read_transforms(store, "/world/robot")
    return {
        "folder": folder,
        "rrd": rrd,
        "scenario": sc,
        "plan": plan[0][0][:, :2],
        "final": pose[-1, :2],
        "args": calls[0][0],
        "kwargs": calls[0][1],
    }


@pytest.fixture(scope="module")
def shots(request, tmp_path_factory) -> Path:
    """The folder of the requesting module's recordings with the test layout and their screenshots."""
    return tmp_path_factory.mktemp(request.module.__name__)


@pytest.fixture(scope="module")
def first_step(recorded, screenshot, shots):
    """The map view on plan_step, paused at the start: step 0, before the first extension."""
    screenshot(rewrite(recorded, shots / "step0.rrd", "plan_step", "paused"), shots / "step0.png")
    return Frame(load(shots / "step0.png"), recorded["scenario"].workspace.extent)


@pytest.fixture(scope="module")
def sim_end(recorded, screenshot, shots):
    """The map view on sim_time, following the data: the last tick of the execution."""
    screenshot(rewrite(recorded, shots / "end.rrd", "sim_time", "following"), shots / "end.png")
    return Frame(load(shots / "end.png"), recorded["scenario"].workspace.extent)


# ------------------------------------------------------------------------------------------- checks
def test_map_is_square_and_framed(first_step):
    f = first_step
    width, height = f.right - f.left, f.bottom - f.top
    assert abs(width - height) <= 0.03 * width, (width, height)  # +x right, +y up: a square workspace
    assert width >= 0.25 * f.img.shape[1]  # the map fills most of its view (45 % of the window) at the default zoom


def test_cost_map_is_cheap_and_expensive_where_the_scenario_says(recorded, first_step):
    f, cmap = first_step, recorded["scenario"].costmap
    xs = np.linspace(-18.5, 18.5, 17)
    measured, truth = [], []
    for y in xs:
        for x in xs:
            if math.hypot(x - OBSTACLE[0], y - OBSTACLE[1]) < OBSTACLE[2] + 2.5:
                continue  # the obstacle and its zone cover the map there
            value, dist = decode(f.patch(x, y, 0.25))
            ok = dist < VIRIDIS_TOL
            if ok.mean() > 0.8:  # markers, labels and outlines are not map colours
                measured.append(float(np.median(value[ok])))
                truth.append(float(cmap.values_xy(np.array([x]), np.array([y]))[0]))
    measured, truth = np.array(measured), np.array(truth)
    assert len(measured) > 200
    assert np.corrcoef(measured, truth)[0, 1] > 0.97
    assert np.mean(np.abs(measured - truth)) < 0.05
    corner = {
        name: float(np.median(decode(f.patch(x, y, 1.2))[0]))
        for name, (x, y) in {
            "top-left": (-18.0, 18.0),
            "top-right": (18.0, 18.0),
            "bottom-left": (-18.0, -18.0),
            "bottom-right": (18.0, -18.0),
        }.items()
    }
    assert corner["top-left"] < 0.15 and corner["top-right"] > 0.85, corner
    assert 0.35 < corner["bottom-left"] < 0.65 and 0.35 < corner["bottom-right"] < 0.65, corner


def test_start_goal_and_obstacle_are_where_they_belong(first_step):
    f = first_step
    n, (cx, cy) = f.colour_centroid(is_start, START[0], START[1], 3.0)
    assert n >= 30 and math.hypot(cx - START[0] - 0.4, cy - START[1]) < 1.0, (n, cx, cy)  # arrow points +x
    n, (cx, cy) = f.colour_centroid(is_goal, GOAL[0], GOAL[1], 2.5)
    assert n >= 30 and math.hypot(cx - GOAL[0], cy - GOAL[1]) < 0.8, (n, cx, cy)
    # no start or goal colour where a mirrored or rotated view would put them
    for x, y in ((START[0], -START[1]), (-START[0], START[1]), (-START[0], -START[1])):
        assert f.colour_centroid(is_start, x, y, 3.0)[0] < 5, (x, y)
    for x, y in ((GOAL[0], -GOAL[1]), (-GOAL[0], -GOAL[1])):
        assert f.colour_centroid(is_goal, x, y, 2.5)[0] < 5, (x, y)
    disk = f.patch(OBSTACLE[0], OBSTACLE[1], 0.8 * OBSTACLE[2])
    assert is_obstacle(disk).mean() > 0.8
    mirrored = f.patch(OBSTACLE[0], -OBSTACLE[1], 0.8 * OBSTACLE[2])
    assert is_obstacle(mirrored).mean() < 0.05


def test_nothing_at_the_map_centre_before_the_first_extension(recorded, first_step):
    f, cmap = first_step, recorded["scenario"].costmap
    value, dist = decode(f.patch(0.0, 0.0, 2.5))  # where a robot without a pose would stand
    assert np.all(dist < VIRIDIS_TOL), f"{int(np.sum(dist >= VIRIDIS_TOL))} non-map pixels at the centre"
    assert abs(float(np.median(value)) - float(cmap.values_xy(np.array([0.0]), np.array([0.0]))[0])) < 0.05
    # nor the final path: it does not exist yet on plan_step 0
    plan = recorded["plan"]
    far = [p for p in plan[:: max(1, len(plan) // 40)] if not _near_marker(p[0], p[1])]
    drawn = [np.mean(decode(f.patch(x, y, 0.3))[1] >= VIRIDIS_TOL) > 0.3 for x, y in far]
    assert len(far) >= 5 and not any(drawn), f"{sum(drawn)} of {len(far)} points of the final path drawn at step 0"


def test_robot_and_path_at_the_end_of_the_execution(recorded, sim_end):
    f = sim_end
    x, y = recorded["final"]
    n, (cx, cy) = f.colour_centroid(is_robot, x, y, 3.0)
    assert n >= 30 and math.hypot(cx - x, cy - y) < 1.5, (n, cx, cy, x, y)  # marker plus heading arrow
    plan = recorded["plan"]
    samples = plan[:: max(1, len(plan) // 40)]
    drawn = [np.mean(decode(f.patch(px, py, 0.25))[1] >= VIRIDIS_TOL) > 0.3 for px, py in samples]
    assert np.mean(drawn) > 0.9, "the planned / driven path is not visible on sim_time"
