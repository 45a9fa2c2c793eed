"""When to republish each message of a bag: its original timing, scaled by ``rate``."""

from __future__ import annotations

from typing import Iterable, Iterator

from .reader import BagMessage


def playback_schedule(messages: Iterable[BagMessage], rate: float = 1.0) -> Iterator[tuple[float, BagMessage]]:
    """``(seconds after the first message, message)`` in recorded (log time) order.

    ``rate`` 2 plays twice as fast; ``rate`` ``inf`` sends everything at once, in order.
    """
    if not rate > 0:
        raise ValueError(f"--rate {rate}: must be positive")
    ordered = sorted(messages, key=lambda m: m.log_time)
    if not ordered:
        return
    start = ordered[0].log_time
    for message in ordered:
        yield (message.log_time - start) / 1e9 / rate, message
