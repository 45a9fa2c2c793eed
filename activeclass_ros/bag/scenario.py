"""The scenario configuration a bag carries, and the problem rebuilt from it.

The configuration stored is the *effective* one: for a grid scenario (``intruder``,
``wildlife``) its ``config/scenarios/<name>.yaml`` mapping with the ``--set`` overrides
applied; for an explicit model (``medical``, a model file) the model file mapping of the
problem, task overrides included.  :func:`rebuild_problem` turns it back into the problem,
so a bag replays and draws the same map even after the installed configuration changed.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import yaml

from ..core.model import ModelError
from ..core.model_file import dump_model
from ..core.problem import ClassificationProblem
from ..domains.config import apply_overrides, read_scenario_file
from ..domains.intruder import IntruderProblem
from ..domains.wildlife import WildlifeProblem
from ..domains.scenarios import config_dir, load_problem
from .errors import BagError
from .metadata import RunMetadata

#: Grid scenarios built from their configuration mapping (``from_config``).
DOMAIN_PROBLEMS = {"intruder": IntruderProblem, "wildlife": WildlifeProblem}


def effective_config(scenario: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The configuration mapping of ``scenario`` (a name or model file) with ``overrides`` applied."""
    if scenario in DOMAIN_PROBLEMS:
        return apply_overrides(read_scenario_file(config_dir() / "scenarios" / f"{scenario}.yaml"), overrides)
    problem = load_problem(scenario, overrides)
    return dump_model(problem.model, problem.task)


def run_metadata(scenario: str, overrides: dict[str, Any], *, planner: str, seed: int,
                 parameters: dict[str, Any]) -> RunMetadata:
    """The metadata of a run of ``scenario``: validates it by building the problem once."""
    config = effective_config(scenario, overrides)
    problem = problem_from_config(scenario, config)
    return RunMetadata(scenario=scenario, scenario_config=yaml.safe_dump(config, sort_keys=False, width=120),
                       overrides=dict(overrides), model=problem.name, planner=planner, seed=int(seed),
                       parameters=dict(parameters))


def problem_from_config(scenario: str, config: dict[str, Any],
                        overrides: dict[str, Any] | None = None) -> ClassificationProblem:
    """Build the problem of a configuration mapping, with further ``overrides`` on top."""
    if scenario in DOMAIN_PROBLEMS:
        return DOMAIN_PROBLEMS[scenario].from_config(apply_overrides(config, overrides or {}))
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "model.yaml"
        path.write_text(yaml.safe_dump(config, sort_keys=False))
        return load_problem(str(path), overrides or {})


def rebuild_problem(run: RunMetadata, overrides: dict[str, Any] | None = None) -> ClassificationProblem:
    """The recorded problem (plus ``overrides``); :class:`BagError` if the configuration is unusable."""
    try:
        config = yaml.safe_load(run.scenario_config)
        if not isinstance(config, dict):
            raise ModelError("the configuration is not a mapping")
        return problem_from_config(run.scenario, config, overrides)
    except (ModelError, yaml.YAMLError) as err:
        raise BagError(f"cannot rebuild scenario {run.scenario!r} from the bag's configuration: {err}") from None
