"""Messages a subscriber never got, found from the publishers' sequence numbers.

Every DDS writer numbers its samples 1, 2, 3, ...; rclpy hands a subscription callback the
message info with ``publication_sequence_number`` and ``publisher_gid`` (Fast DDS gives both).
A reliable reader that falls behind a keep-last writer loses the samples the writer overwrote,
without any event; the sequence numbers show it: a message whose number is more than one past
the last one of its publisher follows a gap.  :class:`SequenceGaps` counts those per topic, with
the time span they fall in.  The first message of each publisher starts its count (what it
published before this subscriber matched is not a loss).  Plain Python, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TopicGaps:
    """The gaps of one topic: messages lost, gaps (runs of lost messages), and the time span
    (ns, the publishers' stamps of the messages around them) from the first gap's start to the
    last gap's end."""

    lost: int = 0
    gaps: int = 0
    first_ns: int = 0
    last_ns: int = 0

    def describe(self) -> str:
        span = (self.last_ns - self.first_ns) * 1e-9
        return f"{self.lost} message(s) lost in {self.gaps} gap(s) within {span:.1f} s"


class SequenceGaps:
    """Per topic and publisher, the last sequence number seen; per topic, the :class:`TopicGaps`."""

    def __init__(self):
        self.topics: dict[str, TopicGaps] = {}
        self._last: dict[tuple[str, bytes], tuple[int, int]] = {}  # (topic, publisher) -> (sequence, time ns)

    def see(self, topic: str, publisher: bytes, sequence: int | None, time_ns: int) -> int:
        """A message of ``topic`` from ``publisher`` numbered ``sequence`` (``None``: the middleware
        gives none, nothing is known) taken at ``time_ns``; the messages lost just before it."""
        if sequence is None:
            return 0
        key = (topic, publisher)
        previous = self._last.get(key)
        self._last[key] = (max(sequence, previous[0]) if previous else sequence, time_ns)
        if previous is None or sequence <= previous[0] + 1:
            return 0
        lost = sequence - previous[0] - 1
        gaps = self.topics.setdefault(topic, TopicGaps(first_ns=previous[1]))
        gaps.lost += lost
        gaps.gaps += 1
        gaps.last_ns = time_ns
        return lost

    @property
    def lost(self) -> int:
        return sum(gaps.lost for gaps in self.topics.values())

    def describe(self) -> str:
        """One line: ``topic: N message(s) lost in G gap(s) within S s; ...`` (empty: none)."""
        return "; ".join(f"{topic}: {gaps.describe()}" for topic, gaps in sorted(self.topics.items()))
