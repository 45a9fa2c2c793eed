"""ROS 2 nodes: thin adapters between ``activeclass_msgs`` and the ROS-free core."""

import signal


def _stop(signum, frame):
    raise SystemExit(0)


def stop_quietly_on_signals() -> None:
    """Make SIGINT and SIGTERM a clean exit (status 0, no traceback) until rclpy installs its own
    handlers: a node executable calls this before its imports (rclpy, numba: about a second)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
