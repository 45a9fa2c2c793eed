"""Node processes on a private ROS domain: what ``activeclass demo`` and the node tests start.

:func:`isolated_environment` is a ROS domain no traffic leaves; :func:`claim_domain` finds
one that nobody on this host uses; :class:`NodeProcess` runs one node executable
(``python -m activeclass_ros.nodes.<module>``, as ``ros2 run`` would) with its params file,
logging to a file, and stops it cleanly.  No rclpy here, but in :func:`claim_domain`'s probe.
"""

from __future__ import annotations

import ctypes
import fcntl
import json
import random
import signal
import subprocess
import sys
import tempfile
from pathlib import Path


class DriverError(RuntimeError):
    """The nodes, or the driver's exchange with them, failed (printed as one line by the CLI)."""


def isolated_environment(domain_id: int) -> dict[str, str]:
    """Environment variables of a ROS domain that no traffic leaves (this host only)."""
    env = {"ROS_DOMAIN_ID": str(domain_id), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}  # no shared-memory files left behind by a killed node
    return env


#: Seconds a candidate ROS domain is watched for other nodes before the demo takes it.
DOMAIN_PROBE_SECONDS = 1.5
#: The domain ids the demo draws from (those every DDS port mapping allows on one host).
DOMAIN_IDS = range(1, 102)


def _lock_domain(domain_id: int):
    """An exclusive, non-blocking lock of ``domain_id`` among the demos of this host (the open
    lock file, held while it stays open), or ``None`` when another demo holds it."""
    lock = open(Path(tempfile.gettempdir()) / f"activeclass-ros-domain-{domain_id}.lock", "a")
    try:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        lock.close()
        return None
    return lock


def claim_domain(requested: int | None):
    """A ROS domain nobody uses: locked against the other demos of this host and with no node
    found on it in :data:`DOMAIN_PROBE_SECONDS`.  ``requested`` (``--domain-id``) is checked the
    same way and refused when busy; otherwise the ids are tried in random order.  Returns the
    domain and its lock (keep it open while the demo runs)."""
    from .episode_driver import domain_nodes  # rclpy only when a domain is claimed

    if requested is not None and requested not in DOMAIN_IDS:
        raise DriverError(f"--domain-id {requested}: choose one in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}")
    for domain_id in [requested] if requested is not None else random.sample(DOMAIN_IDS, len(DOMAIN_IDS)):
        lock = _lock_domain(domain_id)
        users = ["another activeclass demo"] if lock is None else domain_nodes(domain_id, DOMAIN_PROBE_SECONDS)
        if not users:
            return domain_id, lock
        if lock is not None:
            lock.close()
        if requested is not None:
            raise DriverError(f"ROS domain {domain_id} is in use ({', '.join(users[:5])}); choose another --domain-id")
    raise DriverError(f"no free ROS domain in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}")


def _die_with_parent() -> None:
    """In the child: get SIGTERM when the demo dies (Linux), so no node outlives a killed demo."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


class NodeProcess:
    """One node executable run as ``python -m activeclass_ros.nodes.<module>``, logging to a file.

    ``parameters`` become ``-p name:=value``: a list as a YAML (JSON) sequence, left out when
    empty (an empty array has no type on the command line), anything else as its text.  A
    ``namespace`` (``/r1``) moves the node and its (relative) topics.
    """

    def __init__(self, module: str, params_file: Path, parameters: dict[str, object], env: dict[str, str],
                 log_dir: Path, namespace: str = ""):
        self.name = module.removesuffix("_node")
        self.log_path = log_dir / f"{self.name}{namespace.replace('/', '_')}.log"
        command = [sys.executable, "-m", f"activeclass_ros.nodes.{module}", "--ros-args", "--params-file",
                   str(params_file)]
        if namespace:
            command += ["-r", f"__ns:={namespace}"]
        for key, value in parameters.items():
            if isinstance(value, (list, tuple)):
                if not value:
                    continue
                value = json.dumps(list(value))
            command += ["-p", f"{key}:={value}"]
        with open(self.log_path, "w") as log:
            self.process = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT,
                                            stdin=subprocess.DEVNULL, preexec_fn=_die_with_parent)

    def check_alive(self) -> None:
        """Raise :class:`DriverError` (one line: the status and the node's last error) when it has exited."""
        if self.process.poll() is not None:
            status = self.process.returncode
            how = f"was killed (signal {-status})" if status < 0 else f"exited with status {status}"
            errors = [line for line in self.tail(40).splitlines() if "[ERROR]" in line or "[FATAL]" in line]
            raise DriverError(f"the {self.name} node {how}" + (f": {errors[-1].split(']: ', 1)[-1]}" if errors else ""))

    def tail(self, lines: int = 15) -> str:
        return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])

    def stop(self) -> None:
        """SIGINT (a clean rclpy shutdown), then SIGKILL if it does not exit in time."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
