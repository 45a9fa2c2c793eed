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
from ..core.model import ModelError
from ..core.model_file import load_model_file
from ..core.problem import ClassificationProblem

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


def explicit_with_overrides(path: Path, overrides: dict[str, Any]) -> ExplicitProblem:
    """An explicit model file with task overrides (``horizon``, ``cost_bound``, ``thresholds.v``...)."""
    model, task = load_model_file(path)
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


def _medical(overrides: dict[str, Any]) -> ClassificationProblem:
    return explicit_with_overrides(config_dir() / "models" / "medical.yaml", overrides)


def _intruder(overrides: dict[str, Any]) -> ClassificationProblem:
    from .intruder import build_intruder  # the grid world: imported only when needed

    return build_intruder(config_dir() / "scenarios" / "intruder.yaml", overrides)


def _wildlife(overrides: dict[str, Any]) -> ClassificationProblem:
    from .wildlife import build_wildlife  # compiled kernels: import numba only when needed

    return build_wildlife(config_dir() / "scenarios" / "wildlife.yaml", overrides)


#: Scenario name -> builder taking the ``--set`` overrides.
SCENARIOS: dict[str, Callable[[dict[str, Any]], ClassificationProblem]] = {
    "medical": _medical,
    "intruder": _intruder,
    "wildlife": _wildlife,
}


def load_problem(spec: str, overrides: dict[str, Any] | None = None) -> ClassificationProblem:
    """A scenario name or a model file path, with overrides applied."""
    overrides = overrides or {}
    if spec in SCENARIOS:
        return SCENARIOS[spec](overrides)
    path = Path(spec)
    if not path.exists():
        raise ModelError(f"{spec}: no such model file or scenario (scenarios: {', '.join(SCENARIOS)})")
    return explicit_with_overrides(path, overrides)
