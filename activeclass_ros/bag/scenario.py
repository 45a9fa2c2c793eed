"""The scenario configuration a bag carries, and the problem rebuilt from it.

The configuration stored is the *effective* one
(:func:`~activeclass_ros.domains.scenarios.effective_config`): for a grid scenario
(``intruder``, ``wildlife``) its ``config/scenarios/<name>.yaml`` mapping with the ``--set``
overrides applied; for an explicit model (``medical``, a model file) the model file mapping of
the problem, task overrides included.  :func:`rebuild_problem` turns it back into the problem
(:func:`~activeclass_ros.domains.scenarios.load_problem` with ``config=``), so a bag replays and
draws the same map even after the installed configuration changed.
"""

from __future__ import annotations

from typing import Any

import yaml

from ..core.model import ModelError
from ..core.problem import ClassificationProblem
from ..domains.scenarios import effective_config, load_problem
from .errors import BagError
from .metadata import RunMetadata


def run_metadata(scenario: str, overrides: dict[str, Any], *, planner: str, seed: int,
                 parameters: dict[str, Any]) -> RunMetadata:
    """The metadata of a run of ``scenario``: validates it by building the problem once."""
    config = effective_config(scenario, overrides)
    problem = load_problem(scenario, config=config)
    return RunMetadata(scenario=scenario, scenario_config=yaml.safe_dump(config, sort_keys=False, width=120),
                       overrides=dict(overrides), model=problem.name, planner=planner, seed=int(seed),
                       parameters=dict(parameters))


def rebuild_problem(run: RunMetadata, overrides: dict[str, Any] | None = None) -> ClassificationProblem:
    """The recorded problem (plus ``overrides``); :class:`BagError` if the configuration is unusable."""
    try:
        config = yaml.safe_load(run.scenario_config)
        if not isinstance(config, dict):
            raise ModelError("the configuration is not a mapping")
        return load_problem(run.scenario, overrides, config=config)
    except (ModelError, yaml.YAMLError) as err:
        raise BagError(f"cannot rebuild scenario {run.scenario!r} from the bag's configuration: {err}") from None
