"""Example tracker: publishes a CSV file's positions as ``activeclass_msgs/TargetPosition`` (docs/field.md).

A stand-in for a real tracker, and the pattern to copy into one: each row ``time,target_id,x,y``
(seconds from the first row; metres in ``frame_id``, REP 105 ``map``: x east, y north) is
published at its time (counted from when ``min_subscribers`` subscribers listen) on
``activeclass/position`` with ``header.stamp`` = the time it is sent
and ``header.frame_id`` = ``frame_id``.  A classifier with ``input:=position`` takes each row as
one step of that target.  With ``loop:=true`` the file starts again after its last row (the ids
stay, so after ``session_timeout`` of the classifier a new episode starts).  A real tracker does
the same from its own callback: fill ``target_id`` with its track id, ``position`` with the
track's position in the classifier's ``map_frame`` (transform it there first: the classifier has
no tf2) and ``covariance`` with the track's 3x3 position covariance.

    python -m activeclass_ros.nodes.example_tracker --ros-args -p positions:=walk.csv
"""

from __future__ import annotations

if __name__ == "__main__":  # a signal during the imports below is a clean stop too
    from . import stop_quietly_on_signals
    stop_quietly_on_signals()

import csv
import math
import sys
from pathlib import Path

from rclpy.node import Node

from activeclass_msgs.msg import TargetPosition

from . import ros_interface as ri
from .entry import run_node
from .params import ParameterError, Spec, declare

NODE_NAME = "example_tracker"
SPECS = (
    Spec("positions", "", "CSV file of time,target_id,x,y rows (seconds from the first row; metres)"),
    Spec("frame_id", "map", "frame of the positions (the classifier's map_frame)"),
    Spec("loop", False, "start the file again after its last row"),
    Spec("min_subscribers", 1, "subscribers (the classifier, a recorder) to wait for before the first row",
         low=0, high=100),
)


def read_positions(path: str) -> list[tuple[float, str, float, float]]:
    """The rows of a positions CSV (a header line ``time,target_id,x,y`` is skipped), in time order."""
    rows = []
    try:
        with open(path, newline="") as handle:
            for number, row in enumerate(csv.reader(handle), start=1):
                if not row or (number == 1 and row[0].strip() == "time"):
                    continue
                try:
                    t, target_id, x, y = row[0], row[1].strip(), row[2], row[3]
                    rows.append((float(t), target_id, float(x), float(y)))
                except (IndexError, ValueError):
                    raise ParameterError(f"parameter positions: {path}:{number}: expected time,target_id,x,y, "
                                         f"got {row!r}") from None
    except OSError as err:
        raise ParameterError(f"parameter positions: {path}: {err.strerror or err}") from None
    if not rows or not all(math.isfinite(r[0]) for r in rows):
        raise ParameterError(f"parameter positions: {path}: no rows with a finite time")
    return sorted(rows, key=lambda r: r[0])


class ExampleTracker(Node):
    """Publishes the rows of ``positions`` at their times (one timer per row: the next one's)."""

    def __init__(self):
        super().__init__(NODE_NAME)
        self.values = declare(self, SPECS)
        if not self.values["positions"]:
            raise ParameterError("parameter positions: give a CSV file (-p positions:=walk.csv)")
        self.rows = read_positions(str(Path(self.values["positions"]).expanduser()))
        self.publisher = self.create_publisher(TargetPosition, ri.POSITION_TOPIC, ri.POSITION_QOS)
        self.next, self.started = 0, None  # the clock starts when min_subscribers listen
        self.timer = self.create_timer(0.01, self.publish_due)
        self.get_logger().info(f"publishing {len(self.rows)} positions of "
                               f"{len({r[1] for r in self.rows})} target(s) from {self.values['positions']}")

    def publish_due(self) -> None:
        """Publish every row whose time has come (none before ``min_subscribers`` subscribed)."""
        if self.started is None:
            if self.publisher.get_subscription_count() < self.values["min_subscribers"]:
                return
            self.started = self.get_clock().now()
        elapsed = (self.get_clock().now() - self.started).nanoseconds * 1e-9
        first = self.rows[0][0]
        while self.next < len(self.rows) and self.rows[self.next][0] - first <= elapsed:
            _, target_id, x, y = self.rows[self.next]
            msg = TargetPosition(target_id=target_id)
            msg.header.stamp, msg.header.frame_id = self.get_clock().now().to_msg(), self.values["frame_id"]
            msg.position.x, msg.position.y = x, y
            self.publisher.publish(msg)
            self.next += 1
        if self.next == len(self.rows) and self.values["loop"]:
            self.next, self.started = 0, self.get_clock().now()


def main(args: list[str] | None = None) -> int:
    """``ros2 run activeclass_ros example_tracker --ros-args -p positions:=walk.csv``."""
    return run_node(ExampleTracker, NODE_NAME, __doc__, SPECS, args)


if __name__ == "__main__":
    sys.exit(main())
