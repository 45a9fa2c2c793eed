"""ROS 2 nodes: thin adapters between ``activeclass_msgs`` and the ROS-free core."""

import os
import signal
import sys


#: Whether the node executable's imports are done (:func:`imports_done`, called by ``run_node``).
_imported = False


def _stop(signum, frame):
    """During the imports nothing is open: exit at once (an exception raised inside a C extension's
    import, numpy's, would surface as an ImportError with a traceback); after them, a SystemExit
    that unwinds, so what the node opened is closed (rclpy's own handlers call this one too)."""
    if not _imported:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    raise SystemExit(0)


def imports_done() -> None:
    """The node executable has imported everything: from now on a signal unwinds (:func:`_stop`)."""
    global _imported
    _imported = True


def stop_quietly_on_signals() -> None:
    """Make SIGINT and SIGTERM a clean exit (status 0, no traceback) until rclpy installs its own
    handlers: a node executable calls this before its imports (rclpy, numba: about a second)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
