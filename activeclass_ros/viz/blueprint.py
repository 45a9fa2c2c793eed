"""The viewer layout: map (or stage and treatment states), belief plots, bars and the text log.

The layout depends only on the problem and on a :class:`~.rerun_log.RunLayout` (the targets,
the episodes' time spans, whether a UAV flies), so the classifier's live log and
``activeclass view`` of its bag build the same blueprint.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from ..core.problem import ClassificationProblem
from .rerun_log import (BAR_LABEL_Y, BAR_SCALE, BAR_SLOT, EPISODE_TIMELINE, STEP_TIMELINE, TIMELINE, EpisodeSpan,
                         RunLayout, target_root)
from .scene import GridScene, grid_scene

#: Height of one legend line in belief units at the screenshots' plot size (the band above 1).
LEGEND_LINE = 0.055


def map_title(scene: GridScene, layout: RunLayout) -> str:
    """What the map view draws, naming only what this scenario has."""
    rows, cols = scene.shape
    marks = ["obstacles red"] + (["sensitive zone green"] if scene.sensitive else []) + (
        ["hiding cell yellow"] if scene.hiding else [])
    if layout.has_uav:
        moving = "UAV black cross; animals orange (seen as kangaroo) or purple (other); sight lines grey"
    else:
        moving = "target dot and its path in the episode"
    return f"{rows}x{cols} map: {', '.join(marks)}; {moving}"


def shown_episode(layout: RunLayout, episode: int | None) -> int | None:
    """``episode`` if given (it must be in the run), else the last one; ``None`` without episodes."""
    if episode is not None:
        if episode not in layout.episodes:
            have = sorted(layout.episodes)
            seen = f"{have[0]}..{have[-1]}" if have else "none"
            raise ValueError(f"episode {episode} is not in the run (episodes {seen})")
        return episode
    return max(layout.episodes) if layout.episodes else None


def activeclass_blueprint(problem: ClassificationProblem, layout: RunLayout, episode: int | None = None) -> rrb.Blueprint:
    """Left: the map with trajectories (or the medical stage and treatment states) over the text
    log; right: per target, the belief in every value with its thresholds and decisions --
    first zoomed to ``episode`` (default: the last), the whole run one tab further -- over the
    current belief as bars, targets side by side."""
    scene, targets = grid_scene(problem), layout.target_ids or ["t0"]
    shown = shown_episode(layout, episode)
    span = layout.episodes.get(shown) if shown is not None else None
    if scene is None:
        world: rrb.View = rrb.StateTimelineView(
            origin="/targets", contents=[f"+ /{target_root(t)}/stage" for t in targets]
            + [f"+ /{target_root(t)}/treatment" for t in targets],
            name="stage (state) and treatment (action) of each step", time_view=_time_axis(span))
    else:
        rows, cols = scene.shape
        world = rrb.Spatial2DView(origin="/", contents=["+ /map/**"] + [f"+ /{target_root(t)}/map/**" for t in targets],
                                  name=map_title(scene, layout),
                                  visual_bounds=rrb.VisualBounds2D(x_range=(0.0, float(cols)), y_range=(0.0, float(rows))))
    attribute = problem.task.attribute
    plots = []
    for target in targets:
        origin = f"/{target_root(target)}/belief"
        views = []
        entries = 2 * len(problem.goal_values) + 2  # values, lambdas (at most one each), decisions
        if span is not None:
            verdict = layout.verdicts.get((target, shown), "not decided")
            views.append(_belief_plot(origin, f"{target}, episode {shown}: {verdict}", span, entries))
        views.append(_belief_plot(origin, f"{target}, all episodes: belief in each {attribute} value", None, entries))
        plots.append(rrb.Tabs(*views, active_tab=0, name=target))
    belief = plots[0] if len(plots) == 1 else rrb.Tabs(*plots, active_tab=0)
    slots = len(targets) * (len(problem.goal_values) + 1) - 1
    bars = rrb.Spatial2DView(origin="/", contents=[f"+ /{target_root(t)}/bars/**" for t in targets],
                             name=f"current belief in each {attribute} value (bars, targets side by side) "
                                  "and its lambda (marks)",
                             visual_bounds=rrb.VisualBounds2D(x_range=(-0.5 * BAR_SLOT, (slots - 0.5) * BAR_SLOT),
                                                              y_range=(-1.05 * BAR_SCALE, 2.5 * BAR_LABEL_Y)))
    log = rrb.TextLogView(origin="/", contents=[f"+ /{target_root(t)}/log" for t in targets],
                          name="actions and decisions",
                          columns=rrb.archetypes.TextLogColumns(timeline_columns=[
                              rrb.encodings.TimelineColumn(EPISODE_TIMELINE), rrb.encodings.TimelineColumn(STEP_TIMELINE),
                              rrb.encodings.TimelineColumn(TIMELINE, visible=False)], text_log_columns=[
                              rrb.encodings.TextLogColumn("EntityPath", visible=len(targets) > 1),
                              rrb.encodings.TextLogColumn("LogLevel"), rrb.encodings.TextLogColumn("Body")]))
    selection = None if span is None else rr.encodings.AbsoluteTimeRange(min=span.start, max=span.end)
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(world, log, row_shares=[3, 2] if scene is not None else [1, 2]),
                       rrb.Vertical(belief, bars, row_shares=[3, 2]),
                       column_shares=[1, 1]),
        rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed", time_selection=selection),
    )


def _belief_plot(origin: str, name: str, span: EpisodeSpan | None, entries: int) -> rrb.TimeSeriesView:
    """Belief curves in [0, 1] under a band left free for the legend (``entries`` lines of it, upper
    left), so the legend covers no curve; zoomed to ``span`` if given."""
    top = 1.02 + LEGEND_LINE * entries
    return rrb.TimeSeriesView(origin=origin, name=name, axis_x=_time_axis(span),
                              axis_y=rrb.ScalarAxis(range=(-0.02, top), zoom_lock=True),
                              plot_legend=rrb.PlotLegend(corner="LeftTop"))


def _time_axis(span: EpisodeSpan | None) -> rrb.TimeAxis | None:
    """A time axis showing ``span`` (an :class:`~.rerun_log.EpisodeSpan`) with a margin, wider after
    it (the decision marker at its end stays whole); ``None``: all."""
    if span is None:
        return None
    margin = max((span.end - span.start) // 50, 1)
    return rrb.TimeAxis(view_range=rr.encodings.TimeRange(start=rrb.TimeRangeBoundary.absolute(nanos=span.start - margin),
                                                          end=rrb.TimeRangeBoundary.absolute(nanos=span.end + 4 * margin)))
