"""The viewer layout: map (or stage/treatment timelines), belief plots, bars and the text log."""

from __future__ import annotations

import rerun.blueprint as rrb

from .rerun_log import BAR_SCALE, TIMELINE
from .scene import GridScene


def activeclass_blueprint(scene: GridScene | None, attribute: str, n_values: int, n_targets: int = 1) -> rrb.Blueprint:
    """Left: the map with trajectories (or the medical stage and treatment timelines) over the
    text log; right: the belief in every value of ``attribute`` with its thresholds over time,
    over the current belief as bars (``n_values`` per target, ``n_targets`` side by side)."""
    if scene is None:
        world = rrb.TimeSeriesView(origin="timeline", name="stage and treatment (1-based index)")
    else:
        rows, cols = scene.shape
        world = rrb.Spatial2DView(origin="map", name="map: obstacles red, sensitive zone green, hiding cell yellow",
                                  visual_bounds=rrb.VisualBounds2D(x_range=(0.0, float(cols)),
                                                                   y_range=(0.0, float(rows))))
    plots = rrb.TimeSeriesView(origin="belief", name=f"belief in each {attribute} value and its threshold",
                               axis_y=rrb.ScalarAxis(range=(0.0, 1.0), zoom_lock=True))
    slots = max(n_targets, 1) * (n_values + 1) - 1
    bars = rrb.Spatial2DView(origin="bars", name="current belief (bars) and thresholds (marks)",
                             visual_bounds=rrb.VisualBounds2D(x_range=(-0.6, slots - 0.4), y_range=(-1.05 * BAR_SCALE, 0.05 * BAR_SCALE)))
    log = rrb.TextLogView(origin="log", name="actions and decisions")
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(world, log, row_shares=[3, 2]), rrb.Vertical(plots, bars, row_shares=[3, 2]),
                       column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
    )
