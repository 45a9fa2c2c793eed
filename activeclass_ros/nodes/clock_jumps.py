"""Clock jumps: a node's ROS clock going back, leaping forward, or changing its time source.

With ``use_sim_time`` a node's clock follows ``/clock``, which goes back when a bag player starts
again; flipping ``use_sim_time`` swaps the time source.  :func:`watch_clock` registers rclpy's
jump callback (``Clock.create_jump_callback`` with a ``JumpThreshold``) for any jump back, a
jump forward of more than ``min_forward`` seconds and every change of time source, and hands
each as ``on_jump(seconds, new_source)`` (``new_source`` empty unless the source changed).  The
callback runs on the thread that moved the clock (the executor's ``/clock`` subscription): it
must not block.
"""

from __future__ import annotations

from typing import Callable

from rclpy.clock import ClockChange, JumpHandle, JumpThreshold, TimeJump
from rclpy.duration import Duration

#: The time source a clock change switches to, as a jump's detail names it.
NEW_SOURCES = {ClockChange.ROS_TIME_ACTIVATED: "sim time (use_sim_time: /clock)",
               ClockChange.ROS_TIME_DEACTIVATED: "system time (use_sim_time off)"}


def watch_clock(node, on_jump: Callable[[float, str], None], min_forward: float | None) -> JumpHandle:
    """Call ``on_jump(seconds, new_source)`` on every jump of ``node``'s clock back, forward by more
    than ``min_forward`` seconds (``None``: forward jumps are not watched) and on every change of
    time source; the handle (``unregister()`` it when done)."""
    threshold = JumpThreshold(min_forward=Duration(nanoseconds=int(min_forward * 1e9)) if min_forward else None,
                              min_backward=Duration(nanoseconds=-1), on_clock_change=True)

    def jumped(jump: TimeJump) -> None:
        on_jump(jump.delta.nanoseconds * 1e-9, NEW_SOURCES.get(jump.clock_change, ""))

    return node.get_clock().create_jump_callback(threshold, post_callback=jumped)
