"""Signing and verifying messages: the sender's counter, the receiver's checks, the rejection log.

A :class:`Signer` gives each message its identity and counter (the sender's clock in ns, made
strictly increasing, as MAVLink 2's signing timestamp) and seals it; a :class:`Verifier`
accepts a message only if all hold, in this order (the first that fails is the
:class:`Reason`): it is signed, its sender has a public key, the sender is allowed on the
message's topic, the tag is valid, the counter is inside the time window around the receiver's
clock and above the last counter accepted from that sender for that type.  A rejected message
changes nothing but the counts; :class:`RejectionLog` says each new kind of rejection at once
and further ones at most once per period.
"""

from __future__ import annotations

import enum
import fnmatch
import threading
import time
from collections import Counter
from typing import Callable, Mapping

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from .tags import TagError, seal, tag_valid

#: Seconds a counter may be behind or ahead of the receiver's clock (clock skew and delivery
#: delay; a captured message replayed later than this to a receiver that never saw it is refused).
DEFAULT_WINDOW = 30.0


class Reason(enum.Enum):
    """Why a message was rejected."""

    UNSIGNED = "unsigned"
    UNKNOWN_SENDER = "unknown sender (no public key)"
    NOT_ALLOWED = "sender not allowed on this topic"
    BAD_TAG = "bad tag (tampered, or signed with another key)"
    OUTSIDE_WINDOW = "counter outside the time window (old or replayed)"
    REPLAYED = "replayed (counter not above the last accepted)"


class Signer:
    """The identity ``name`` with its private key: counters and tags for its messages."""

    def __init__(self, name: str, key: Ed25519PrivateKey, clock: Callable[[], int] = time.time_ns):
        self.name, self.key, self.clock = name, key, clock
        self.last = 0
        #: Held from :meth:`next_counter` to the publish, so counters go out in order.
        self.lock = threading.Lock()

    def next_counter(self) -> int:
        """Now in ns, or one above the last counter if the clock did not move on (hold :attr:`lock`)."""
        self.last = max(self.clock(), self.last + 1)
        return self.last

    def seal(self, type_name: str, data: bytes) -> bytes:
        return seal(self.key, type_name, data)


class Verifier:
    """The checks of the module docstring, with counts of what was accepted and rejected.

    ``allowed`` maps a ROS type name to the identity patterns (``fnmatch``: ``sensor*``) that
    may send it; ``window`` is in seconds (``None``: no time window, as for a recording).
    """

    def __init__(self, public_keys: Mapping[str, Ed25519PublicKey], allowed: Mapping[str, tuple[str, ...]],
                 window: float | None = DEFAULT_WINDOW, clock: Callable[[], int] = time.time_ns):
        self.public_keys, self.allowed, self.clock = dict(public_keys), dict(allowed), clock
        self.window_ns = None if window is None else int(window * 1e9)
        self.last: dict[tuple[str, str], int] = {}  # (sender, type) -> last counter accepted
        self.accepted = 0
        self.rejected: Counter[Reason] = Counter()
        self.lock = threading.Lock()

    def allows(self, sender: str, type_name: str) -> bool:
        return any(fnmatch.fnmatchcase(sender, pattern) for pattern in self.allowed.get(type_name, ()))

    def check(self, type_name: str, data: bytes, sender: str, counter: int) -> Reason | None:
        """``None`` (accepted) or why the serialized message ``data`` from ``sender`` is rejected."""
        reason = self._reason(type_name, data, sender, counter)
        with self.lock:
            if reason is None:
                self.last[(sender, type_name)] = counter
                self.accepted += 1
            else:
                self.rejected[reason] += 1
        return reason

    def _reason(self, type_name: str, data: bytes, sender: str, counter: int) -> Reason | None:
        if not sender:
            return Reason.UNSIGNED
        key = self.public_keys.get(sender)
        if key is None:
            return Reason.UNKNOWN_SENDER
        if not self.allows(sender, type_name):
            return Reason.NOT_ALLOWED
        try:
            if not tag_valid(key, type_name, data):
                return Reason.BAD_TAG
        except TagError:
            return Reason.BAD_TAG
        if self.window_ns is not None and abs(self.clock() - counter) > self.window_ns:
            return Reason.OUTSIDE_WINDOW
        if counter <= self.last.get((sender, type_name), -1):
            return Reason.REPLAYED
        return None

    def rejected_total(self) -> int:
        return sum(self.rejected.values())


class RejectionLog:
    """Rate-limited words for rejections: the first of each (type, reason, sender) at once, then at
    most one line per ``period`` seconds counting the rest."""

    def __init__(self, period: float = 10.0, clock: Callable[[], float] = time.monotonic):
        self.period, self.clock = period, clock
        self.seen: set[tuple[str, Reason, str]] = set()
        self.unsaid = 0
        self.said_at = -float("inf")

    def note(self, topic: str, reason: Reason, sender: str) -> str | None:
        """The line to log for this rejection, or ``None`` (counted for the next line)."""
        key = (topic, reason, sender)
        now = self.clock()
        if key not in self.seen:
            self.seen.add(key)
            self.said_at = now
            return (f"rejected a message on {topic} from {sender or 'a sender without keys'!s}: {reason.value}; "
                    f"it changes nothing (counted on /diagnostics; further ones at most every {self.period:g} s)")
        self.unsaid += 1
        if now - self.said_at < self.period:
            return None
        line = f"rejected {self.unsaid} more message(s) (latest on {topic} from {sender or '-'}: {reason.value})"
        self.unsaid, self.said_at = 0, now
        return line
