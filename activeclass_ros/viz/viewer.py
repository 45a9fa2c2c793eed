"""Starting rerun viewers that listen on the loopback interface only.

rerun's own ``spawn()`` (``rr.spawn``, ``RecordingStream.spawn``, ``ViewerClient.spawn``)
starts a viewer whose server binds every interface (the viewer's ``--bind`` defaults to
0.0.0.0): anyone on the network could then stream into it or read the classifications it
holds.  This package starts its viewers here instead, with ``--bind 127.0.0.1``:

* :func:`spawn_viewer` -- the interactive viewer (``activeclass view`` on a display, the
  classifier's ``rerun: spawn``), detached so that it outlives the command, as rerun's spawn
  does; a viewer already listening on the port is used, as rerun's spawn does too;
* :func:`spawn_headless_viewer` -- the windowless viewer of :mod:`.screenshot`, which
  :func:`stop_viewer` ends.

Each viewer runs in a session of its own: the ``rerun`` of a virtual environment is a Python
launcher that starts the viewer binary as its child, so stopping the launcher alone would
leave the viewer running; :func:`stop_viewer` ends the whole session.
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

LOOPBACK = "127.0.0.1"
#: The port rerun's viewers listen on by default.
DEFAULT_PORT = 9876
#: Seconds a viewer may take to start listening.
START_SECONDS = 30.0
#: Seconds an interactive viewer must stay up after it listens to count as started (without a
#: display it listens, then exits at once).
STAY_SECONDS = 1.0


class ViewerUnavailable(RuntimeError):
    """No viewer could be started (no executable, no display, no Vulkan driver, a busy port)."""


def viewer_executable() -> str:
    """The ``rerun`` viewer of this environment (next to the interpreter, else on ``PATH``)."""
    beside = Path(sys.executable).parent / "rerun"
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if found is None:
        raise ViewerUnavailable("no rerun viewer executable (pip install rerun-sdk)")
    return found


def grpc_url(port: int) -> str:
    """The address the SDK streams to for a viewer on ``LOOPBACK:port``."""
    return f"rerun+http://{LOOPBACK}:{port}/proxy"


def spawn_viewer(port: int | None = None) -> str:
    """An interactive viewer on ``LOOPBACK:port`` (default :data:`DEFAULT_PORT`; an existing
    one, or a new detached one); its URL.

    Raises :class:`ViewerUnavailable` when a new viewer does not start: without a display it
    exits right after it starts listening."""
    port = DEFAULT_PORT if port is None else port
    if _listening(port):
        return grpc_url(port)
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    hint = "" if display else " (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    viewer = _start([viewer_executable(), "--bind", LOOPBACK, "--port", str(port)])
    try:
        _wait_listening(viewer, port, "the rerun viewer")
    except ViewerUnavailable as err:
        raise ViewerUnavailable(f"{err}{hint}") from None
    stays = time.monotonic() + STAY_SECONDS
    while time.monotonic() < stays:
        if viewer.poll() is not None:
            stop_viewer(viewer)
            raise ViewerUnavailable(f"the rerun viewer exited with status {viewer.returncode} after it started{hint}")
        time.sleep(0.05)
    return grpc_url(port)


def spawn_headless_viewer(port: int) -> subprocess.Popen:
    """A headless viewer on ``LOOPBACK:port``, once it accepts connections; end it with :func:`stop_viewer`."""
    viewer = _start([viewer_executable(), "--headless", "--bind", LOOPBACK, "--port", str(port),
                     "--hide-welcome-screen"], errors=subprocess.PIPE)  # short-lived: its errors go in the message
    _wait_listening(viewer, port, "the headless viewer")
    return viewer


def stop_viewer(process: subprocess.Popen, grace: float = 10.0) -> None:
    """End a viewer started here and every process of its session: SIGTERM, then SIGKILL to what
    is left after ``grace`` seconds."""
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


def free_port() -> int:
    """A port on the loopback interface that nothing listens on now."""
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def _start(command: list[str], errors=subprocess.DEVNULL) -> subprocess.Popen:
    """``command`` in a session of its own; its stderr to ``errors`` (a detached, long-lived viewer
    must not write into a pipe nobody reads)."""
    return subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errors,
                            start_new_session=True)


def _wait_listening(viewer: subprocess.Popen, port: int, what: str) -> None:
    ends = time.monotonic() + START_SECONDS
    while time.monotonic() < ends:
        if viewer.poll() is not None:
            stop_viewer(viewer)
            said = "" if viewer.stderr is None else viewer.stderr.read().decode(errors="replace").strip()[-300:]
            raise ViewerUnavailable(f"{what} exited with status {viewer.returncode} before it listened on "
                                    f"{LOOPBACK}:{port}" + (f": {said}" if said else ""))
        if _listening(port):
            return
        time.sleep(0.1)
    stop_viewer(viewer)
    raise ViewerUnavailable(f"{what} did not listen on {LOOPBACK}:{port} within {START_SECONDS:g} s")


def _listening(port: int) -> bool:
    with socket.socket() as probe:
        return probe.connect_ex((LOOPBACK, port)) == 0


def _session_alive(process: subprocess.Popen) -> bool:
    """Whether any process of ``process``'s session (the launcher reaped, its children) still runs."""
    process.poll()  # reap the launcher when it has exited
    try:
        os.killpg(process.pid, 0)
    except ProcessLookupError:
        return False
    return True
