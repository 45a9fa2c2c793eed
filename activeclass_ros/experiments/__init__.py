"""Reproductions of the paper's experiments (``activeclass experiment NAME``), one module each.

Every module has ``FILES`` (the files it writes) and ``run(options: ExperimentOptions) ->
dict``; it writes those JSON and PNG files under ``options.out_dir`` (``docs/results/`` by
default) and returns the JSON record.  Existing results are never replaced unless
``options.force``.  Experiments that play many episodes run them with ``options.episodes()``
(:mod:`activeclass_ros.scaleout`).  ``docs/REPRODUCTION.md`` discusses the results.
"""

from __future__ import annotations

import importlib

from ..files.outputs import check_output

#: Experiment name -> module under ``activeclass_ros.experiments``.
EXPERIMENTS = {
    "medical": "medical",  # Table 2 and the missing mu* figure (Section 5.1)
    "intruder": "intruder",  # Section 5.2 at gamma = 0.1, closed loop, gamma sweep
    "wildlife": "wildlife",  # Section 5.3: time per decision and success vs horizon
    "episodes": "episodes",  # one episode per domain drawn step by step (Fig. 7)
    "convergence": "convergence",  # estimate error and bias vs mu* as the budget grows (future work)
}


def _module(name: str):
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r} (choose from {', '.join(EXPERIMENTS)})")
    return importlib.import_module(f"{__name__}.{EXPERIMENTS[name]}")


def check_outputs(name: str, options) -> None:
    """Refuse (``OutputError``) to run the named experiment over existing results without
    ``options.force``; creates the output folder."""
    module = _module(name)
    options.out_dir.mkdir(parents=True, exist_ok=True)
    for file in module.FILES:
        check_output(options.out_dir / file, force=options.force)


def run_experiment(name: str, options) -> dict:
    """Run the named experiment (see :data:`EXPERIMENTS`) after :func:`check_outputs`."""
    check_outputs(name, options)
    return _module(name).run(options)
