"""Which classifier plans a target: a stable hash share of the target ids (no ROS).

``N`` classifier processes on one ROS domain (``shard_count`` N, ``shard_index`` 0..N-1) split
the targets between them: target ``t`` belongs to shard ``crc32(t) mod N``, the same in every
process, on every machine and across restarts.  Each shard answers only its own targets'
reports and leaves the rest to the others, so no target is planned twice or never, and a
shard's restart costs only its own targets.  ROS 2 is the distributed engine: shards on
several machines of one domain spread the targets over their cores (docs/ros.md, "Shards").
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass


def shard_of(target_id: str, count: int) -> int:
    """The shard of ``target_id`` among ``count``: ``crc32(id) mod count`` (stable everywhere)."""
    return zlib.crc32(target_id.encode()) % count


@dataclass(frozen=True)
class Shard:
    """This classifier's share: shard ``index`` of ``count``."""

    index: int = 0
    count: int = 1

    def __post_init__(self):
        if self.count < 1 or not 0 <= self.index < self.count:
            raise ValueError(f"shard {self.index} of {self.count}: need 0 <= shard_index < shard_count")

    def owns(self, target_id: str) -> bool:
        """Whether this shard plans ``target_id``."""
        return self.count == 1 or shard_of(target_id, self.count) == self.index

    def __str__(self) -> str:
        return f"shard {self.index} of {self.count}"
