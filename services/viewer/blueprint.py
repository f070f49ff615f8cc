"""The viewer's default layout: the field (2D, y up), the robots in 3D, the events, per-robot and fleet plots.

The 2D view's origin is "/" so the y flip logged on `field` puts y up on screen; the 3D view's origin is `field`
itself, where no flip applies. Trails, swaths and detections accumulate: their visible time range runs from the
start of the timeline to the time cursor.
"""

from __future__ import annotations

from collections.abc import Sequence

import rerun.blueprint as rrb

from services.viewer.logger import FLEET_PLOTS, PLOTS, SIM_TIME, TICK

FIELD_MARGIN_M = 0.05


def _history() -> rrb.VisibleTimeRanges:
    """From the beginning of the timeline to the cursor, on both timelines."""
    return rrb.VisibleTimeRanges(
        [
            rrb.VisibleTimeRange(
                timeline, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
            )
            for timeline in (SIM_TIME, TICK)
        ]
    )


def default_blueprint(
    robot_ids: Sequence[str], bounds: tuple[float, float, float, float] | None = None
) -> rrb.Blueprint:
    """The default blueprint for a fleet of `robot_ids` on a field of `bounds` (x0, y0, x1, y1), metres."""
    history = _history()
    overrides: dict[str, rrb.VisibleTimeRanges] = {"field/detections": history}
    for rid in robot_ids:
        overrides[f"field/trails/{rid}"] = history
        overrides[f"field/swaths/{rid}"] = history
    visual_bounds = None
    if bounds is not None:
        x0, y0, x1, y1 = bounds
        m = FIELD_MARGIN_M
        visual_bounds = rrb.VisualBounds2D(
            x_range=[x0 - m, x1 + m], y_range=[-y1 - m, -y0 + m]
        )  # y is flipped
    only_3d = ["- /field/3d/**", "- /field/truth/3d/**"] + [
        f"- /field/robots/{rid}/3d/**" for rid in robot_ids
    ]
    field_view = rrb.Spatial2DView(
        name="Field",
        origin="/",
        contents=["+ /field/**", *only_3d],
        overrides=overrides,  # type: ignore[arg-type]  # VisibleTimeRanges is a valid override value
        visual_bounds=visual_bounds,
    )
    view3d = rrb.Spatial3DView(
        name="Robots 3D (real size)",
        origin="/field",
        contents=["+ /field/3d/**", "+ /field/truth/3d/**"]
        + [f"+ /field/robots/{rid}/3d/**" for rid in robot_ids],
    )
    events = rrb.TextLogView(name="Events", origin="/events")
    mission = rrb.TextDocumentView(name="Mission", origin="/mission")
    robot_tabs = [
        rrb.Vertical(
            *[
                rrb.TimeSeriesView(name=f"{rid} {name.replace('_', ' ')}", origin=f"/plots/{rid}/{name}")
                for name in PLOTS
            ],
            name=rid,
        )
        for rid in robot_ids
    ]
    fleet = rrb.Vertical(
        *[rrb.TimeSeriesView(name=f"fleet {name}", origin=f"/plots/fleet/{name}") for name in FLEET_PLOTS],
        name="fleet",
    )
    right = rrb.Tabs(*robot_tabs, fleet, name="Plots")
    left = rrb.Vertical(
        field_view,
        rrb.Horizontal(view3d, rrb.Tabs(events, mission), column_shares=[1, 1]),
        row_shares=[3, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.TimePanel(timeline=SIM_TIME, state="collapsed"),
        collapse_panels=True,
    )
