"""Which target to plan next, and until when: earliest deadline first, in a share of the time left.

The classifier answers every report within ``deadline`` seconds of its *arrival*, for every
target at once (docs/ros.md).  Its one planning thread plans one target at a time, so the
order and the time each plan gets decide whether the deadlines hold:

* the target whose report has the earliest deadline goes first (targets without a deadline
  last, in the order they came);
* its plan may run until ``now + (deadline - now) / (1 + waiting)``, where ``waiting`` is the
  number of targets still queued behind it -- every one of which has a later deadline, so each
  gets at least as large a share when its turn comes.  More targets at once mean fewer
  simulations each, not later actions.

:class:`PlanQueue` holds the targets waiting for a plan, one report each (a newer report of a
queued target takes the older one's place, and the caller answers the older one unplanned).
Plain Python, no ROS: the node (:mod:`activeclass_ros.nodes.classifier_node`) adapts it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Generic, TypeVar

Item = TypeVar("Item")


@dataclass
class Waiting(Generic[Item]):
    """One queued target: what the caller keeps for it and its deadline (``None``: none)."""

    item: Item
    deadline: float | None
    order: int  # arrival order, the tie-break


class PlanQueue(Generic[Item]):
    """The targets waiting for a plan, by target id."""

    def __init__(self):
        self._waiting: dict[str, Waiting[Item]] = {}
        self._arrivals = 0

    def __len__(self) -> int:
        return len(self._waiting)

    def __contains__(self, target_id: str) -> bool:
        return target_id in self._waiting

    def push(self, target_id: str, item: Item, deadline: float | None) -> None:
        """Queue ``target_id`` with ``deadline`` (a clock reading, or ``None``).  A target is queued
        once: take its older report out first (:meth:`pop`) and answer it, or it would be lost."""
        if target_id in self._waiting:
            raise ValueError(f"target {target_id!r} is already waiting for a plan")
        self._waiting[target_id] = Waiting(item, deadline, self._arrivals)
        self._arrivals += 1

    def pop(self, target_id: str) -> Item | None:
        """Take ``target_id`` out of the queue (its item, or ``None`` if it was not queued)."""
        waiting = self._waiting.pop(target_id, None)
        return None if waiting is None else waiting.item

    def next(self, now: float) -> tuple[str, Item, float | None]:
        """Take the earliest-deadline target: ``(target id, item, plan until)`` where ``plan until``
        is ``now`` plus its share of the time left, ``(deadline - now) / (1 + still waiting)``
        (at least ``now``; ``None`` without a deadline).  Raises ``IndexError`` when empty."""
        if not self._waiting:
            raise IndexError("no target is waiting for a plan")
        target_id = min(self._waiting, key=lambda t: (self._waiting[t].deadline is None,
                                                      self._waiting[t].deadline or 0.0, self._waiting[t].order))
        waiting = self._waiting.pop(target_id)
        if waiting.deadline is None:
            return target_id, waiting.item, None
        return target_id, waiting.item, now + max(0.0, waiting.deadline - now) / (1 + len(self._waiting))
