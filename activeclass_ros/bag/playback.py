"""When to republish each message of a bag: its original timing, scaled by ``rate``."""

from __future__ import annotations

from typing import Iterable, Iterator

from .reader import BagMessage


def playback_schedule(messages: Iterable[BagMessage], rate: float = 1.0) -> Iterator[tuple[float, BagMessage]]:
    """``(seconds after the first message, message)`` for ``messages`` in log-time order (streamed,
    as :meth:`~activeclass_ros.bag.reader.Bag.messages` gives them).

    ``rate`` 2 plays twice as fast; ``rate`` ``inf`` sends everything at once, in order.
    """
    if not rate > 0:
        raise ValueError(f"--rate {rate}: must be positive")
    start = None
    for message in messages:
        if start is None:
            start = message.log_time
        yield (message.log_time - start) / 1e9 / rate, message
