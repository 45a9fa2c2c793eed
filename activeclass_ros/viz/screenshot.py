"""Headless screenshots of a recording: a rerun viewer without a window renders it to a PNG.

Needs a Vulkan driver; on a machine without a GPU that is Mesa's lavapipe
(``scripts/system_deps.sh`` installs ``mesa-vulkan-drivers``), selected with
``WGPU_BACKEND=vulkan``.  The viewer listens on the loopback interface only, on a free port
(:func:`~activeclass_ros.viz.viewer.spawn_headless_viewer`).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from .rerun_log import TIMELINE
from .viewer import ViewerUnavailable, free_port, grpc_url, spawn_headless_viewer, stop_viewer

#: Seconds the viewer gets to load and paint, and its start-up notifications to fade.
SETTLE_SECONDS = 10.0


def vulkan_available() -> bool:
    """Whether a Vulkan driver (ICD) is installed, as the headless viewer needs."""
    folders = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
    return any(Path(f).is_dir() and any(Path(f).glob("*.json")) for f in folders)


def screenshot_rrd(rrd_path: str | Path, png_path: str | Path, *, at_ns: int | None = None,
                   settle: float = SETTLE_SECONDS) -> Path:
    """Open ``rrd_path`` in a headless viewer (1920x1080) and save what it shows to ``png_path``,
    with the time cursor at ``at_ns`` (nanoseconds since the epoch; default: the end)."""
    if not vulkan_available():
        raise ViewerUnavailable("no Vulkan driver: install mesa-vulkan-drivers (scripts/system_deps.sh)")
    from rerun.experimental import ViewerClient

    os.environ.setdefault("WGPU_BACKEND", "vulkan")
    png_path = Path(png_path).resolve()
    port = free_port()
    process = spawn_headless_viewer(port)
    try:
        viewer = ViewerClient.connect(grpc_url(port))
        viewer.open(str(Path(rrd_path).resolve()))
        if at_ns is not None:
            viewer.set_time(TIMELINE, timestamp=np.datetime64(int(at_ns), "ns"), play_state="paused")
        time.sleep(settle)
        viewer.save_screenshot(str(png_path))
    finally:
        stop_viewer(process)
    return png_path
