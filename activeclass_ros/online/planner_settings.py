"""How each target's planner is built: :class:`PlannerSettings` and the per-target seed (no ROS).

The classifier node builds them from its parameters, the offline replay from a bag's run
metadata; :meth:`PlannerSettings.make` is the per-target factory the
:class:`~activeclass_ros.online.tracking.Tracker` calls.
"""

from __future__ import annotations

import time
import zlib
from dataclasses import dataclass

from ..core.planner import Planner
from ..core.problem import ClassificationProblem
from ..core.solvers import PLANNER_OPTIONS, make_planner

#: Multiplier of the run seed in :func:`planner_seed` (a prime: runs and targets do not collide).
PLANNER_SEED_STRIDE = 1_000_003


def planner_seed(seed: int, target_id: str) -> int:
    """A per-target seed, stable across runs (the planners of two targets differ)."""
    return (seed * PLANNER_SEED_STRIDE + zlib.crc32(target_id.encode())) % 2**31


@dataclass(frozen=True)
class PlannerSettings:
    """How each target's planner is built and run (the classifier's ``planner``, ``samples``,
    ``seed``, ``deadline`` and planner-option parameters); :meth:`make` is the per-target
    planner factory.  The options (``exploration``, ``estimator``, ``backup``,
    ``keep_statistics``) apply to the planners that take them
    (:data:`~activeclass_ros.core.solvers.PLANNER_OPTIONS`)."""

    planner: str
    samples: int = 1000
    seed: int = 0
    deadline: float = 0.0  # seconds per step; 0: none
    exploration: float = 1.0
    estimator: str = "max"
    backup: str = "bellman"
    keep_statistics: bool = True

    @property
    def time_limit(self) -> float | None:
        """The deadline in seconds, ``None`` for none."""
        return self.deadline or None

    @property
    def options(self) -> dict:
        """The options the chosen planner takes, with their values."""
        return {name: getattr(self, name) for name in PLANNER_OPTIONS[self.planner]}

    def warm_up(self, problem: ClassificationProblem) -> float:
        """One throw-away decision at the root (a planner of its own, within the deadline), so
        that compilation and the problem's caches do not cut the first real decision short;
        the seconds it took.  The classifier node does it when configured, the offline replay
        before replaying, so both plan their first decision alike."""
        started = time.perf_counter()
        self.make(problem, "").plan(problem.root(), None if self.time_limit is None else started + self.time_limit)
        return time.perf_counter() - started

    def make(self, problem: ClassificationProblem, target_id: str) -> Planner:
        """The planner of ``target_id``, seeded with :func:`planner_seed`."""
        return make_planner(self.planner, problem, samples=self.samples, seed=planner_seed(self.seed, target_id),
                            time_limit=self.time_limit, **self.options)
