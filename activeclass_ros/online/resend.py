"""When the simulator sends a target's last report again: ``timeout`` seconds without an answer.

The liveness rule of the protocol (``docs/ros.md``, "Protocol"): a target whose decision has
not arrived gets its last report again once ``timeout`` seconds passed since its last report
or its last answer (an action), so a lost message or a restarted classifier (which answers
``ABORTED`` for an episode it never saw start) cannot stall the loop.  Plain Python, no ROS:
the simulator node (:mod:`activeclass_ros.nodes.simulator_node`) adapts it.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable


class ResendClock:
    """The last contact of every undecided target, and which of them are due a re-send.

    ``timeout`` is in seconds of ``clock`` (``0``: never re-send).  ``resent`` counts the
    re-sends since the clock was built.
    """

    def __init__(self, timeout: float, clock: Callable[[], float] = time.monotonic):
        self.timeout = timeout
        self.clock = clock
        self.resent = 0
        self._contact: dict[str, float] = {}

    def touch(self, target_id: str) -> None:
        """A report of ``target_id`` went out, or an answer to it came in: its timeout starts again."""
        self._contact[target_id] = self.clock()

    def forget(self, target_id: str) -> None:
        """``target_id`` is decided: it is never due again (until it is touched)."""
        self._contact.pop(target_id, None)

    def clear(self) -> None:
        """A new episode: no target has been heard of yet."""
        self._contact.clear()

    def due(self, undecided: Iterable[str]) -> list[str]:
        """The ``undecided`` targets (sorted) silent for more than ``timeout``; counted as re-sent
        (the caller sends their last reports, which touches them)."""
        if self.timeout <= 0:
            return []
        now = self.clock()
        late = [t for t in sorted(undecided) if now - self._contact.get(t, now) > self.timeout]
        self.resent += len(late)
        return late
