"""Whether a bag's recorded messages are authentic: every tag checked against a keystore.

The recorder keeps each message's bytes as received, tag included, so a recording is
tamper-evident: :func:`verify_bag` checks every activeclass message of the bag with a
:class:`~activeclass_ros.trust.verifier.Verifier` holding the keystore's public keys, as a node
would, but with no time window (the messages are old by design); the counters must still rise
per sender and type.  A message of a definition without the ``signature`` field (a bag from
before signing) is *unsigned*.  No ROS is needed (the bag's own schemas decode the sender and
counter; the tag is checked on the recorded bytes).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..online.senders import ALLOWED_SENDERS, senders_on
from ..trust.verifier import Reason, Verifier
from .reader import Bag

#: Rejections :class:`Authenticity` lists one by one (the rest are counted).
LISTED = 20


@dataclass
class Authenticity:
    """Per topic: messages verified, and rejected by :class:`Reason`; the first rejections in detail."""

    verified: Counter = field(default_factory=Counter)            # topic -> count
    rejected: dict[str, Counter] = field(default_factory=dict)    # topic -> Reason -> count
    examples: list[dict[str, Any]] = field(default_factory=list)  # the first LISTED rejections

    @property
    def authentic(self) -> bool:
        """Whether every activeclass message of the bag verified."""
        return not self.rejected

    def rejected_count(self, topic: str | None = None) -> int:
        topics = [topic] if topic is not None else list(self.rejected)
        return sum(sum(self.rejected.get(t, Counter()).values()) for t in topics)

    def to_json(self) -> dict[str, Any]:
        topics = sorted(set(self.verified) | set(self.rejected))
        return {"authentic": self.authentic, "verified": sum(self.verified.values()),
                "rejected": self.rejected_count(),
                "topics": {t: {"verified": self.verified[t],
                               **{r.name.lower(): n for r, n in sorted(self.rejected.get(t, {}).items(),
                                                                       key=lambda item: item[0].name)}}
                           for t in topics},
                "examples": self.examples}


def verify_bag(bag: Bag, public_keys: Mapping[str, Any], type_names: tuple[str, ...] = tuple(ALLOWED_SENDERS)
               ) -> Authenticity:
    """Check every message of ``type_names`` (default: the signed activeclass types) in ``bag``."""
    verifiers: dict[int, Verifier] = {}  # by policy (the position steps have their own senders)
    result = Authenticity()
    for message in bag.messages(*type_names):
        allowed = senders_on(message.topic)
        verifier = verifiers.setdefault(id(allowed), Verifier(public_keys, allowed, window=None))
        signature = getattr(bag.decode(message), "signature", None)
        if signature is None:
            reason, sender = Reason.UNSIGNED, ""
        else:
            sender = signature.sender
            reason = verifier.check(message.channel.type_name, message.data, sender, int(signature.counter))
        if reason is None:
            result.verified[message.topic] += 1
            continue
        result.rejected.setdefault(message.topic, Counter())[reason] += 1
        if len(result.examples) < LISTED:
            result.examples.append({"topic": message.topic, "log_time": message.log_time, "sender": sender,
                                    "reason": reason.value})
    return result
