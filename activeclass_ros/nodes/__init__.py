"""ROS 2 nodes: thin adapters between ``activeclass_msgs`` and the ROS-free core."""

import os
import signal
import sys


def _stop(signum, frame):
    """Before rclpy is initialised nothing is open: exit at once (an exception raised inside a C
    extension's import, numpy's, would surface as an ImportError with a traceback); after it, a
    SystemExit that unwinds (a node that keeps its own handlers, the recorder, closes its bag)."""
    ok = getattr(sys.modules.get("rclpy"), "ok", None)  # None while rclpy is not (fully) imported
    if ok is None or not ok():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    raise SystemExit(0)


def stop_quietly_on_signals() -> None:
    """Make SIGINT and SIGTERM a clean exit (status 0, no traceback) until rclpy installs its own
    handlers: a node executable calls this before its imports (rclpy, numba: about a second)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
