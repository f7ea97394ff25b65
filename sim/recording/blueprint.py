"""The recording's default layout (its blueprint): the top-down map on the left, the plots by unit over the
whole run and the text documents on the right (see docs/recording.md for the views).
"""

from __future__ import annotations

from collections.abc import Mapping

import rerun.blueprint as rrb

from planner.model.scenario import Scenario
from sim.recording.geometry import layout

__all__ = ["blueprint", "map_view"]


def _accumulate(timeline: str) -> rrb.VisibleTimeRanges:
    """Show everything logged on ``timeline`` up to the time cursor (a growing tree, the path driven so far)."""
    return rrb.VisibleTimeRanges(
        timeline=timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )


def map_view(scenario: Scenario, name: str = "Map (top-down, +x right, +y up)") -> rrb.Spatial3DView:
    """The top-down map view: a camera straight above the scene with +y up; the tree and the trail
    accumulate up to the time cursor, everything else shows its latest value."""
    eye, target = layout(scenario).camera()
    return rrb.Spatial3DView(
        name=name,
        origin="/world",
        eye_controls=rrb.EyeControls3D(position=eye, look_target=target, eye_up=[0.0, 1.0, 0.0]),
        line_grid=rrb.LineGrid3D(visible=False),
        overrides={
            "/world/plan/tree/edges": _accumulate("plan_step"),
            "/world/plan/tree/nodes": _accumulate("plan_step"),
            "/world/sim/trail": _accumulate("sim_time"),
        },
    )


def _plot(
    name: str,
    contents: list[str],
    timeline_s: float | None,
    y: tuple[float, float] | None,
) -> rrb.TimeSeriesView:
    """A time-series view over the whole run; the title names the series (a legend box covers small plots)."""
    axis_x = None
    if timeline_s is not None and timeline_s > 0:  # the whole run, not a fixed window
        # margins so that the first and the last points (a run's end, the protocol's end) are not cut by the frame
        axis_x = rrb.TimeAxis(
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seconds=-0.02 * timeline_s),
                end=rrb.TimeRangeBoundary.absolute(seconds=1.05 * timeline_s),
            )
        )
    return rrb.TimeSeriesView(
        name=name,
        origin="/",
        contents=contents,
        axis_x=axis_x,
        axis_y=rrb.ScalarAxis(range=y) if y is not None else None,
        plot_legend=rrb.PlotLegend(visible=False),
    )


def blueprint(
    scenario: Scenario,
    *,
    sim_end_s: float | None = None,
    plan_end_s: float | None = None,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    has_plan: bool = True,
    timeline: str | None = None,
    play_state: str | None = None,
) -> rrb.Blueprint:
    """The recording's default layout: the map on the left; plots (by unit, whole run) and texts on the right.

    ``sim_end_s``: the simulation's last time (None: no simulation); ``plan_end_s``: the protocol's end;
    ``ranges``: y ranges of the simulation plots; ``timeline`` / ``play_state``: the time panel's (default:
    sim_time when there is a simulation, else plan_step).
    """
    ranges = dict(ranges or {})
    has_sim = sim_end_s is not None
    # Plots name their series in the title (a legend box would cover the data of a small plot); the ones with
    # long titles get the full width.
    sim_plots = rrb.Vertical(
        _plot(
            "Tracking error (m): position (orange), cross-track (blue); estimation error (green)",
            ["/sim/tracking/position_error_m", "/sim/tracking/cross_track_error_m", "/sim/tracking/estimation_error_m"],
            sim_end_s,
            None,
        ),
        rrb.Horizontal(
            _plot("Heading error (rad)", ["/sim/tracking/heading_error_rad"], sim_end_s, ranges.get("heading")),
            _plot("Running cost C at the robot (cost/s)", ["/sim/cost/running"], sim_end_s, None),
        ),
        rrb.Horizontal(
            _plot("J_sim (orange), J_plan (white)", ["/sim/cost/J_sim", "/sim/cost/J_plan"], sim_end_s, None),
            _plot("Actuator saturation (1 = at the limit)", ["/sim/wheels/saturated"], sim_end_s, (-0.1, 1.1)),
        ),
        _plot(
            "Wheel speeds (rad/s): left (blue), right (orange); light = commanded, dark = measured",
            ["/sim/wheels/cmd", "/sim/wheels/meas"],
            sim_end_s,
            ranges.get("wheels"),
        ),
        name="Simulation (sim_time)",
    )
    plan_plots = rrb.Vertical(
        _plot(
            "Protocol: best J so far (line), J of each successful run (dots)",
            ["/plan/protocol/best_cost", "/plan/protocol/run_cost"],
            plan_end_s,
            None,
        ),
        _plot(
            "Protocol: run outcome (1 = success, 0 = failure)",
            ["/plan/protocol/run_success"],
            plan_end_s,
            (-0.15, 1.15),
        ),
        row_shares=[2.0, 1.0],
        name="Planning (plan_time)",
    )
    plots = rrb.Tabs(sim_plots, plan_plots, active_tab=0 if has_sim else 1)
    texts = rrb.Tabs(
        rrb.TextDocumentView(name="Summary", origin="/info/summary_text"),
        rrb.TextDocumentView(name="Legend", origin="/info/legend"),
        rrb.TextDocumentView(name="Scenario", origin="/info/scenario"),
        rrb.TextDocumentView(name="Planner", origin="/info/planner"),
        rrb.TextDocumentView(name="Run parameters", origin="/info/params"),
    )  # the JSON texts (/info/summary, /info/robot, /info/meta) are in the streams panel
    if timeline is None:
        timeline = "sim_time" if has_sim else ("plan_step" if has_plan else "plan_time")
    return rrb.Blueprint(
        rrb.Horizontal(
            map_view(scenario), rrb.Vertical(plots, texts, row_shares=[2.6, 1.0]), column_shares=[1.25, 1.0]
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline, play_state=play_state),
    )
