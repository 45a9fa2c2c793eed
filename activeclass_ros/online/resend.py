"""When the simulator sends a target's last report again: ``timeout`` seconds without an answer.

The liveness rule of the protocol (``docs/ros.md``, "Protocol"): a target whose decision has
not arrived gets its last report again once ``timeout`` seconds passed since its last report
or its last answer (an action), so a lost message or a restarted classifier (which answers
``ABORTED`` for an episode it never saw start) cannot stall the loop.  A classifier that joins
(more classifiers listen than at the last look: one restarted after a crash, a new shard) gets
every undecided target's report at once, without waiting for the timeout: the report may have
gone to a classifier that is gone.  Plain Python, no ROS:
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
        self._listeners = 0

    def listeners(self, count: int) -> bool:
        """``count`` classifiers listen now; whether more than at the last look (one joined)."""
        joined, self._listeners = count > self._listeners, count
        return joined

    def touch(self, target_id: str) -> None:
        """A report of ``target_id`` went out, or an answer to it came in: its timeout starts again."""
        self._contact[target_id] = self.clock()

    def forget(self, target_id: str) -> None:
        """``target_id`` is decided: it is never due again (until it is touched)."""
        self._contact.pop(target_id, None)

    def clear(self) -> None:
        """A new episode: no target has been heard of yet."""
        self._contact.clear()

    def due(self, undecided: Iterable[str], everyone: bool = False) -> list[str]:
        """The ``undecided`` targets (sorted) silent for more than ``timeout`` -- with ``everyone``
        (a classifier joined) every one already sent -- counted as re-sent (the caller sends their
        last reports, which touches them)."""
        if self.timeout <= 0:
            return []
        now = self.clock()
        late = [t for t in sorted(undecided) if t in self._contact
                and (everyone or now - self._contact[t] > self.timeout)]
        self.resent += len(late)
        return late
