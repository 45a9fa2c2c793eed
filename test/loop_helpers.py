"""Helpers of the planning-loop tests (no ROS): a recording LoopOutput, arrivals stamped now.

The ``planning_loops`` fixture that starts loops with them lives in conftest.py.
"""

from __future__ import annotations

import threading
import time
from typing import NamedTuple

from activeclass_ros.online.planning_loop import Arrival, PlanningLoop


class PlannedStep(NamedTuple):
    """One action the loop published: for which target, episode and step, which action, by which
    planner, and when (``perf_counter``)."""

    target_id: str
    episode: int
    step: int
    action: int
    planner: str
    at: float


class RecordingOutput:
    """A :class:`~activeclass_ros.online.planning_loop.LoopOutput` that keeps everything the loop
    publishes (position steps too) and lets a test wait for it."""

    def __init__(self):
        self.loop: PlanningLoop | None = None
        self.actions: list[PlannedStep] = []
        self.beliefs, self.decisions, self.answers, self.steps, self.logs = [], [], [], [], []
        self.changed = threading.Condition()

    def _keep(self, where: list, item):
        with self.changed:
            where.append(item)
            self.changed.notify_all()
        return item

    def action(self, update, run_id, result):
        belief = update.belief
        return self._keep(self.actions, PlannedStep(update.target_id, belief.episode, belief.step, result.action,
                                                    self.loop.settings.planner, time.perf_counter()))

    def belief(self, arrival, update):
        return self._keep(self.beliefs, (arrival.report.target_id, update.status, update.detail))

    def decision(self, decision):
        return self._keep(self.decisions, decision)

    def answered(self, arrival, published):
        self._keep(self.answers, (arrival, published))

    def position_step(self, arrival):
        return self._keep(self.steps, arrival.report)

    def log(self, level, text, throttle=0.0):
        self._keep(self.logs, (level, text))

    def wait(self, condition, timeout=30.0) -> bool:
        with self.changed:
            return self.changed.wait_for(condition, timeout)


def arrival_now(report) -> Arrival:
    """``report`` (or a position) arriving now."""
    return Arrival(report, time.perf_counter(), time.time_ns())
