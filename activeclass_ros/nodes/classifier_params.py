"""The classifier node's parameters: their specs, and what they make of the problem and planners.

:data:`CLASSIFIER_SPECS` declares every parameter (``config/params/classifier.yaml``,
``docs/ros.md``); :func:`effective_overrides` turns the task parameters (``horizon``,
``cost_bound``, ``thresholds``) into scenario overrides
(:meth:`~activeclass_ros.core.solvers.PlannerSettings.from_parameters` the planner parameters
into the planner description), and :func:`open_rerun_logger` the ``rerun`` parameter into the
live logger.  A bad value raises :class:`~activeclass_ros.nodes.params.ParameterError`
with the parameter's name.  ``activeclass demo`` reads what a launched classifier will run with
through :func:`launch_overrides`.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rclpy.parameter import Parameter

from ..core.problem import ClassificationProblem
from ..core.solvers import BACKUPS, ESTIMATORS, PLANNER_NAMES
from ..domains.scenarios import parse_overrides
from ..domains.georef import DEFAULT_ORIGIN, DEFAULT_RESOLUTION, Georeference, grid_georeference
from ..online.positions import DEFAULT_MISMATCH_LIMIT, PositionInput, supports_positions
from ..online.tracking import DEFAULT_MAX_TARGETS
from .params import PROBLEM_SPECS, ParameterError, Spec, load_selected_problem, params_file_values, spec_defaults

if TYPE_CHECKING:
    from ..viz.live import LiveRerunLogger

NODE_NAME = "classifier"
#: The classifier's inputs: the simulator's step reports, or an outside tracker's positions.
INPUTS = ("report", "position")

CLASSIFIER_SPECS = PROBLEM_SPECS + (
    Spec("planner", "mcts", "planner: exact policy, CB-AMS, MCTS or the domain's heuristic", choices=PLANNER_NAMES,
         dynamic=True),
    Spec("samples", 1000, "samples per decision: MCTS simulations, CB-AMS N_i", low=1, high=10**9, dynamic=True),
    Spec("deadline", 0.1, "seconds per step from observation received to action published; 0: none",
         low=0.0, high=3600.0, dynamic=True),
    Spec("thresholds", Parameter.Type.DOUBLE_ARRAY,
         "lambda per value in (0.5, 1]: empty = the scenario's, one = every value, else one per value", dynamic=True),
    Spec("horizon", -1, "step bound H; -1: the scenario's", low=-1, high=10**6),
    Spec("cost_bound", -1.0, "cost bound D (.inf: none); -1: the scenario's", low=-1.0, high=math.inf),
    Spec("seed", 0, "random seed of the planners (each target's planner derives its own)", low=0, high=2**31 - 1),
    Spec("exploration", 1.0, "UCB1 exploration constant of ams/mcts (1: the paper's sqrt(2 ln n / N))",
         low=0.0, high=1e6, dynamic=True),
    Spec("estimator", "max", "CB-AMS: value a finished node stores (max; paper: as printed; backup: the Bellman "
         "backup over the memoised children)", choices=ESTIMATORS, dynamic=True),
    Spec("backup", "bellman", "MCTS: Q backup (bellman: partial Bellman backup, mean: Algorithm 3)",
         choices=BACKUPS, dynamic=True),
    Spec("keep_statistics", True, "MCTS: keep the node statistics across episodes (warm first decisions)",
         dynamic=True),
    Spec("target_ids", Parameter.Type.STRING_ARRAY, "accepted target ids; empty: any target announced at step 0"),
    Spec("max_targets", DEFAULT_MAX_TARGETS, "targets tracked at once, each with a planner: a new one evicts the "
         "least recently heard decided one and is refused when all are open", low=1, high=100_000),
    Spec("shard_index", 0, "this classifier's share of the targets, 0 .. shard_count - 1 (docs/ros.md, Shards)",
         low=0, high=9_999),
    Spec("shard_count", 1, "classifiers that split the targets by a stable hash of their ids; 1: all targets",
         low=1, high=10_000),
    Spec("session_timeout", 30.0, "seconds without a report after which an open episode ends ABORTED; 0: never",
         low=0.0, high=1e6),
    Spec("rerun", "", "live rerun logging: empty = off; 'spawn' (a new viewer), a rerun+http:// URL or a .rrd path"),
    Spec("input", "report", "report: the simulator's step reports (activeclass/observation); position: a tracker's "
         "positions (activeclass/position, activeclass/point; docs/field.md)", choices=INPUTS),
    Spec("map_frame", "map", "frame of the positions and of the classifier's markers (REP 105 map: x east, y north, m)"),
    Spec("map_resolution", DEFAULT_RESOLUTION, "metres per grid cell (a map_file's own resolution wins)",
         low=1e-6, high=1e6),
    Spec("map_origin", list(DEFAULT_ORIGIN), "[x, y] (metres, doubles) of the grid's lower-left corner in map_frame; "
         "row 0 is the northern row"),
    Spec("point_target_id", "target", "position mode: the target id of the points on activeclass/point"),
    Spec("mismatch_limit", DEFAULT_MISMATCH_LIMIT, "position mode: steps impossible under every model (re-synchronised) that end an "
         "episode MODEL_MISMATCH", low=1, high=10**6),
    Spec("position_qos", "reliable", "position mode: reliability of the position subscriptions (best_effort also "
         "takes a sensor-data publisher)", choices=("reliable", "best_effort")),
)


def georeference(values: dict[str, Any], problem: ClassificationProblem) -> Georeference | None:
    """Where the problem's grid lies in ``map_frame`` (``None``: no grid); :class:`ParameterError` if the
    parameters disagree with a map_file."""
    layout = getattr(problem, "layout", None)
    if layout is None:
        return None
    try:
        return grid_georeference(layout.georeference, layout.grid.n_rows, layout.grid.n_cols,
                                 values["map_resolution"], values["map_origin"])
    except ValueError as err:
        raise ParameterError(f"parameters map_resolution/map_origin: {err}") from None


def position_input(values: dict[str, Any], problem: ClassificationProblem) -> PositionInput | None:
    """The planning loop's position mode (``input:=position``), ``None`` in report mode."""
    if values["input"] != "position":
        return None
    if not supports_positions(problem):
        raise ParameterError(f"parameter input: position mode takes the intruder world, not {problem.name!r} "
                             "(its state is not one target cell; docs/field.md)")
    return PositionInput(georeference(values, problem), values["map_frame"], values["mismatch_limit"])


def task_overrides(values: dict[str, Any], problem: ClassificationProblem) -> dict[str, Any]:
    """The ``horizon``/``cost_bound``/``thresholds`` parameters as scenario overrides."""
    overrides: dict[str, Any] = {}
    if values["horizon"] >= 0:
        overrides["horizon"] = values["horizon"]
    if values["cost_bound"] >= 0:
        overrides["cost_bound"] = None if math.isinf(values["cost_bound"]) else values["cost_bound"]
    thresholds, goal_values = values["thresholds"], problem.goal_values
    if thresholds:
        if len(thresholds) not in (1, len(goal_values)):
            raise ParameterError(f"parameter thresholds: give 1 or {len(goal_values)} values "
                                 f"(for {', '.join(goal_values)}), got {len(thresholds)}")
        for value, threshold in zip(goal_values, thresholds * len(goal_values) if len(thresholds) == 1 else thresholds):
            if not 0.5 < threshold <= 1.0:
                raise ParameterError(f"parameter thresholds: {threshold!r} for {value!r} is outside (0.5, 1]")
            overrides[f"thresholds.{value}"] = threshold
    return overrides


def effective_overrides(values: dict[str, Any]) -> dict[str, Any]:
    """The scenario overrides the classifier runs with: its ``overrides`` with the ``horizon``,
    ``cost_bound`` and ``thresholds`` parameters on top (what a recording of it must hold)."""
    base = load_selected_problem(values)  # validates the overrides
    return {**parse_overrides(list(values["overrides"])), **task_overrides(values, base)}


def launch_overrides(params_file: Path, parameters: dict[str, Any]) -> dict[str, Any]:
    """:func:`effective_overrides` of a classifier started with ``--params-file params_file`` and
    ``-p name:=value`` for each of ``parameters`` (plain values; the later ones win)."""
    return effective_overrides({**spec_defaults(CLASSIFIER_SPECS), **params_file_values(params_file, NODE_NAME),
                                **parameters})


def open_rerun_logger(problem: ClassificationProblem, sink: str) -> LiveRerunLogger | None:
    """The live logger of the ``rerun`` parameter (``None`` when empty); rerun is imported only here."""
    if not sink:
        return None
    try:
        from ..viz.live import LiveRerunLogger
    except ImportError as err:
        raise ParameterError(f"parameter rerun: rerun-sdk is not installed ({err})") from None
    try:
        return LiveRerunLogger.open(problem, sink)
    except (ValueError, RuntimeError) as err:  # a bad sink, no viewer to spawn, an unwritable file
        raise ParameterError(f"parameter rerun: {str(err).strip().splitlines()[0]}") from None
