"""Reproductions of the paper's experiments (``activeclass experiment NAME``), one module each.

Every module has ``run(options: ExperimentOptions) -> dict``; it writes JSON and PNG files
under ``options.out_dir`` (``docs/results/`` by default) and returns the JSON record.
``docs/REPRODUCTION.md`` discusses the results.
"""

from __future__ import annotations

import importlib

#: Experiment name -> module under ``activeclass_ros.experiments``.
EXPERIMENTS = {
    "medical": "medical",  # Table 2 and the missing mu* figure (Section 5.1)
    "intruder": "intruder",  # Section 5.2 at gamma = 0.1, closed loop, gamma sweep
    "wildlife": "wildlife",  # Section 5.3: time per decision and success vs horizon
    "episodes": "episodes",  # one episode per domain drawn step by step (Fig. 7)
}


def run_experiment(name: str, options) -> dict:
    """Run the named experiment (see :data:`EXPERIMENTS`)."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r} (choose from {', '.join(EXPERIMENTS)})")
    return importlib.import_module(f"{__name__}.{EXPERIMENTS[name]}").run(options)
