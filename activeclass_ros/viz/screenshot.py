"""Headless screenshots of a recording: a rerun viewer without a window renders it to a PNG.

Needs a Vulkan driver; on a machine without a GPU that is Mesa's lavapipe
(``scripts/system_deps.sh`` installs ``mesa-vulkan-drivers``), selected with
``WGPU_BACKEND=vulkan``.  The viewer listens on the loopback interface only (``--bind
127.0.0.1``), on a free port.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .rerun_log import TIMELINE

LOOPBACK = "127.0.0.1"
#: Seconds the viewer may take to start listening.
START_SECONDS = 30.0

#: Seconds the viewer gets to load and paint, and its start-up notifications to fade.
SETTLE_SECONDS = 10.0


class ScreenshotUnavailable(RuntimeError):
    """The machine cannot render headless (no viewer executable or no Vulkan driver)."""


def viewer_executable() -> str:
    """The ``rerun`` viewer of this environment (next to the interpreter, else on ``PATH``)."""
    beside = Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if found is None:
        raise ScreenshotUnavailable("no rerun viewer executable (pip install rerun-sdk)")
    return found


def vulkan_available() -> bool:
    """Whether a Vulkan driver (ICD) is installed, as the headless viewer needs."""
    folders = ("/usr/share/vulkan/icd.d", "/etc/vulkan/icd.d", "/usr/local/share/vulkan/icd.d")
    return any(Path(f).is_dir() and any(Path(f).glob("*.json")) for f in folders)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def spawn_headless_viewer(port: int) -> subprocess.Popen:
    """A headless viewer listening on ``LOOPBACK:port`` only, once it accepts connections; end it
    with :func:`stop_viewer`.

    (``ViewerClient.spawn`` binds every interface, so the viewer is started here.)  It runs in a
    session of its own: the ``rerun`` of a virtual environment is a Python launcher that starts
    the viewer binary as its child, and stopping the launcher alone left the viewer running."""
    viewer = subprocess.Popen([viewer_executable(), "--headless", "--bind", LOOPBACK, "--port", str(port),
                               "--hide-welcome-screen"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              start_new_session=True)
    deadline = time.monotonic() + START_SECONDS
    while time.monotonic() < deadline:
        if viewer.poll() is not None:
            stop_viewer(viewer)
            raise ScreenshotUnavailable(f"the headless viewer exited with status {viewer.returncode}: "
                                        + viewer.stderr.read().decode(errors="replace").strip()[-300:])
        with socket.socket() as probe:
            if probe.connect_ex((LOOPBACK, port)) == 0:
                return viewer
        time.sleep(0.1)
    stop_viewer(viewer)
    raise ScreenshotUnavailable(f"the headless viewer did not listen on {LOOPBACK}:{port} within {START_SECONDS:g} s")


def screenshot_rrd(rrd_path: str | Path, png_path: str | Path, *, at_ns: int | None = None,
                   settle: float = SETTLE_SECONDS) -> Path:
    """Open ``rrd_path`` in a headless viewer (1920x1080) and save what it shows to ``png_path``,
    with the time cursor at ``at_ns`` (nanoseconds since the epoch; default: the end)."""
    if not vulkan_available():
        raise ScreenshotUnavailable("no Vulkan driver: install mesa-vulkan-drivers (scripts/system_deps.sh)")
    from rerun.experimental import ViewerClient

    os.environ.setdefault("WGPU_BACKEND", "vulkan")
    png_path = Path(png_path).resolve()
    port = _free_port()
    process = spawn_headless_viewer(port)
    try:
        viewer = ViewerClient.connect(f"rerun+http://{LOOPBACK}:{port}/proxy")
        viewer.open(str(Path(rrd_path).resolve()))
        if at_ns is not None:
            viewer.set_time(TIMELINE, timestamp=np.datetime64(int(at_ns), "ns"), play_state="paused")
        time.sleep(settle)
        viewer.save_screenshot(str(png_path))
    finally:
        stop_viewer(process)
    return png_path


def stop_viewer(process: subprocess.Popen, grace: float = 10.0) -> None:
    """End a viewer of :func:`spawn_headless_viewer` and every process of its session: SIGTERM,
    then SIGKILL to what is left after ``grace`` seconds."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            break  # the whole session is gone
        ends = time.monotonic() + grace
        while time.monotonic() < ends and _session_alive(process):
            time.sleep(0.05)
        if not _session_alive(process):
            break
    process.wait()


def _session_alive(process: subprocess.Popen) -> bool:
    """Whether any process of ``process``'s session (the launcher reaped, its children) still runs."""
    process.poll()  # reap the launcher when it has exited
    try:
        os.killpg(process.pid, 0)
    except ProcessLookupError:
        return False
    return True
