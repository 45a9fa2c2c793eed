"""Shared plumbing of the experiments: options, progress bars, timing, intervals, JSON output.

Every file an experiment writes replaces its target atomically (a temporary file beside it,
renamed into place: :func:`~activeclass_ros.files.outputs.safe_output`);
:func:`~activeclass_ros.experiments.run_experiment` has checked before the run that
replacing is allowed (``--force``).
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, TypeVar

import numpy as np

from ..files.outputs import safe_output
from ..core.summary import Z90, wilson_interval
from ..scaleout.engine import EpisodeRunner

T = TypeVar("T")


@dataclass(frozen=True)
class ExperimentOptions:
    """How to run an experiment: where to write, how big, which seed, where the episodes run."""

    out_dir: Path
    quick: bool = False  # a small, fast version of every code path (tests, smoke runs)
    seed: int = 0
    progress: bool | None = None  # None: show bars when stderr is a terminal
    force: bool = False  # replace existing results
    runner: EpisodeRunner | None = None  # None: in this process, no results file

    def show_progress(self) -> bool:
        return sys.stderr.isatty() if self.progress is None else self.progress

    def episodes(self) -> EpisodeRunner:
        """The runner of the experiment's episodes (:mod:`activeclass_ros.scaleout`)."""
        return self.runner or EpisodeRunner(progress=self.show_progress())


def progress(items: Iterable[T], options: ExperimentOptions, desc: str, total: int | None = None) -> Iterable[T]:
    """``items`` wrapped in a tqdm bar when progress is shown."""
    if not options.show_progress():
        return items
    from tqdm import tqdm

    return tqdm(items, desc=desc, total=total, leave=False, file=sys.stderr)


def timed(function: Callable[[], T]) -> tuple[T, float]:
    """``(function(), wall-clock seconds)``."""
    start = time.perf_counter()
    result = function()
    return result, time.perf_counter() - start


def interval90(samples: Iterable[float]) -> dict[str, float]:
    """Mean and the empirical 5%-95% range of repeated estimates (the paper's 90% error bars)."""
    x = np.asarray(list(samples), dtype=float)
    return {"mean": float(x.mean()), "low": float(np.quantile(x, 0.05)), "high": float(np.quantile(x, 0.95)),
            "runs": int(len(x))}


def binomial90(successes: int, trials: int) -> dict[str, float]:
    """A success rate with its 90% Wilson score interval."""
    low, high = wilson_interval(successes, trials, Z90)
    return {"rate": successes / trials, "low": low, "high": high, "trials": trials}


def machine() -> dict[str, Any]:
    """Where the numbers were measured (timings are noisy on a shared machine)."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    return {"python": platform.python_version(), "numpy": np.__version__, "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(), "load_average_1min": load}


def write_json(path: Path, record: dict[str, Any]) -> Path:
    """Write ``record`` (infinite floats become null) atomically and return the path."""
    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.generic):
            return clean(x.item())
        return x

    path.parent.mkdir(parents=True, exist_ok=True)
    with safe_output(path, force=True) as temporary:
        temporary.write_text(json.dumps(clean(record), indent=1) + "\n")
    return path
