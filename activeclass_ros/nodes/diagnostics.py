"""``/diagnostics``: each node's health as ``diagnostic_msgs/DiagnosticArray``, about once a second.

One status per node, named ``<node's full name without the leading slash>: <task>``
(``classifier: planning``, ``r1/simulator: episodes``), like ``diagnostic_updater``'s.  The
levels mean:

* **OK**: the node does its job (every decision of the last period within its deadline, no
  report rejected or dropped; the simulator's reports answered);
* **WARN**: it works, degraded: decisions late, reports rejected or dropped, reports re-sent
  because no answer came, no classifier connected while reports wait, or an endpoint of
  incompatible QoS on one of its topics (re-sent reports answered again are counted, never a
  warning by themselves);
* **ERROR**: it fails at its job: planning raised for a target in the last period, or another
  node of its name is on the graph (their messages mix).

The numbers are the node's counts since it was configured (``values``, as strings) and the
level is judged on what changed in the last period.  ``hardware_id`` is the host the node runs
on (:data:`HARDWARE_ID`), so a monitor tells two machines' nodes of one name apart.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass, field
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

#: Seconds between two diagnostics messages.
PERIOD = 1.0
OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", DiagnosticStatus.STALE: "STALE"}
#: The ``hardware_id`` of every status: this host's name.
HARDWARE_ID = socket.gethostname()


@dataclass
class Health:
    """The judgement of one period: a level and why (the worst reason first)."""

    level: bytes = OK
    reasons: list[str] = field(default_factory=list)

    def warn(self, reason: str) -> None:
        self.level = max(self.level, WARN)
        self.reasons.append(reason)

    def error(self, reason: str) -> None:
        self.level = ERROR
        self.reasons.insert(0, reason)

    def message(self, ok: str) -> str:
        return "; ".join(self.reasons) if self.reasons else ok


def diagnostic_status(node: Any, task: str, health: Health, ok_message: str, values: dict[str, Any]) -> DiagnosticStatus:
    """One status of ``node`` for ``task``; ``values`` become ``KeyValue`` strings (floats to 4 digits)."""
    def text(value: Any) -> str:
        return f"{value:.4g}" if isinstance(value, float) else str(value)

    return DiagnosticStatus(level=health.level, name=f"{node.get_fully_qualified_name().lstrip('/')}: {task}",
                            message=health.message(ok_message), hardware_id=HARDWARE_ID,
                            values=[KeyValue(key=k, value=text(v)) for k, v in values.items()])


def diagnostic_array(node: Any, *statuses: DiagnosticStatus) -> DiagnosticArray:
    """The message of ``statuses``, stamped now."""
    msg = DiagnosticArray(status=list(statuses))
    msg.header.stamp = node.get_clock().now().to_msg()
    return msg

