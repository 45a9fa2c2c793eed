"""Named scenarios and model files, with ``--set key=value`` overrides.

``load_problem("medical")`` and ``load_problem("path/to/model.yaml")`` both return a
:class:`~activeclass_ros.core.problem.ClassificationProblem`.  Scenario configurations live
in ``config/`` (installed to ``share/activeclass_ros/config``); see ``docs/scenarios.md``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any, Callable

import yaml

from ..core.explicit_problem import ExplicitProblem
from ..core.model import HMMDP, ModelError, Task
from ..core.model_file import dump_model, load_model_file, model_from_dict
from ..core.problem import ClassificationProblem
from .config import apply_overrides, read_scenario_file

PACKAGE = "activeclass_ros"


def config_dir() -> Path:
    """``$ACTIVECLASS_CONFIG``, the source tree's ``config/``, or an installed share directory.

    Installed share directories are looked up under ``sys.prefix`` (``pip install``) and every
    prefix of ``$AMENT_PREFIX_PATH`` (``colcon build`` workspaces, ROS 2 installs).
    """
    prefixes = [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]
    candidates = [os.environ.get("ACTIVECLASS_CONFIG"),
                  Path(__file__).resolve().parents[2] / "config",
                  *(Path(p) / "share" / PACKAGE / "config" for p in prefixes if p)]
    for candidate in candidates:
        if candidate and (Path(candidate) / "models").is_dir():
            return Path(candidate)
    raise ModelError("cannot find the config directory (set ACTIVECLASS_CONFIG)")


def parse_overrides(pairs: list[str] | None) -> dict[str, Any]:
    """``["gamma=0.2", "grid_size=100"]`` -> ``{"gamma": 0.2, "grid_size": 100}`` (YAML scalars)."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, raw = pair.partition("=")
        if not sep or not key.strip():
            raise ModelError(f"--set {pair!r}: expected key=value")
        try:
            out[key.strip()] = yaml.safe_load(raw) if raw.strip() else ""
        except yaml.YAMLError:
            raise ModelError(f"--set {pair!r}: value is not a valid YAML scalar") from None
    return out


#: Task keys that may be overridden on any explicit model (``thresholds.<value>`` too).
TASK_OVERRIDES = ("horizon", "cost_bound", "attribute", "unsafe_states")


def explicit_with_overrides(model_task: tuple[HMMDP, Task], overrides: dict[str, Any]) -> ExplicitProblem:
    """An explicit model with task overrides (``horizon``, ``cost_bound``, ``thresholds.v``...)."""
    model, task = model_task
    thresholds = dict(task.thresholds)
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key.startswith("thresholds."):
            thresholds[key.split(".", 1)[1]] = value
        elif key == "unsafe_states":
            changes[key] = frozenset([value] if isinstance(value, str) else (value or []))
        elif key in TASK_OVERRIDES:
            changes[key] = float("inf") if key == "cost_bound" and value is None else value
        else:
            raise ModelError(f"--set {key}: unknown key (allowed: {', '.join(TASK_OVERRIDES)}, thresholds.<value>)")
    changes["thresholds"] = thresholds
    return ExplicitProblem(model, task.replace(**changes))


def _intruder(config: dict[str, Any]) -> ClassificationProblem:
    from .intruder import IntruderProblem  # the grid world: imported only when needed

    return IntruderProblem.from_config(config)


def _wildlife(config: dict[str, Any]) -> ClassificationProblem:
    from .wildlife import WildlifeProblem  # compiled kernels: import numba only when needed

    return WildlifeProblem.from_config(config)


#: Grid scenarios: name -> the problem of its configuration mapping (``config/scenarios/<name>.yaml``
#: with the ``--set`` overrides applied).
GRID_SCENARIOS: dict[str, Callable[[dict[str, Any]], ClassificationProblem]] = {
    "intruder": _intruder,
    "wildlife": _wildlife,
}
#: Scenarios that are explicit model files: name -> the file under ``config/models``.
MODEL_SCENARIOS = {"medical": "medical.yaml"}
#: Every scenario name.
SCENARIOS = (*MODEL_SCENARIOS, *GRID_SCENARIOS)


def scenario_config(spec: str) -> dict[str, Any]:
    """The configuration mapping of a scenario name or model file path, as installed (no overrides):
    a grid scenario's ``config/scenarios`` file, or a model file's mapping."""
    if spec in GRID_SCENARIOS:
        return read_scenario_file(config_dir() / "scenarios" / f"{spec}.yaml")
    return dump_model(*load_model_file(_model_path(spec)))


def _model_path(spec: str) -> Path:
    """The model file of an explicit scenario name or a path."""
    path = config_dir() / "models" / MODEL_SCENARIOS[spec] if spec in MODEL_SCENARIOS else Path(spec)
    if not path.exists():
        raise ModelError(f"{spec}: no such model file or scenario (scenarios: {', '.join(SCENARIOS)})")
    return path


def load_problem(spec: str, overrides: dict[str, Any] | None = None,
                 config: dict[str, Any] | None = None) -> ClassificationProblem:
    """A scenario name or a model file path, with overrides applied.

    ``config`` is the configuration mapping to build from instead of the installed one (what
    :func:`effective_config` returned, e.g. stored in a bag): a grid scenario's mapping, or an
    explicit model's (for any other ``spec``).
    """
    overrides = overrides or {}
    if spec in GRID_SCENARIOS:
        base = scenario_config(spec) if config is None else config
        return GRID_SCENARIOS[spec](apply_overrides(base, overrides))
    model_task = model_from_dict(config) if config is not None else load_model_file(_model_path(spec))
    return explicit_with_overrides(model_task, overrides)


def effective_config(spec: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The configuration mapping ``spec`` is built from with ``overrides`` applied, from which
    :func:`load_problem` (``config=``) builds the same problem even after the installed files
    changed: a grid scenario's mapping with the overrides, or the explicit model's mapping with
    the task overrides in it."""
    if spec in GRID_SCENARIOS:
        return apply_overrides(scenario_config(spec), overrides)
    problem = load_problem(spec, overrides)
    return dump_model(problem.model, problem.task)
