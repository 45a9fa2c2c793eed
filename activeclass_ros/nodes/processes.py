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

import yaml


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


def renamed_params_file(params_file: Path, node: str, new_name: str, folder: Path) -> Path:
    """A copy of ``params_file`` in ``folder`` whose sections for ``node`` (``/**/node``, ``node``)
    are for ``new_name`` instead."""
    sections = yaml.safe_load(params_file.read_text()) or {}
    renamed = {(key.rsplit("/", 1)[0] + "/" + new_name if key.rsplit("/", 1)[-1] == node else key): value
               for key, value in sections.items()}
    path = folder / f"{new_name}.params.yaml"
    path.write_text(yaml.safe_dump(renamed, sort_keys=False))
    return path


class NodeProcess:
    """One node executable run as ``python -m activeclass_ros.nodes.<module>``, logging to a file.

    ``parameters`` become ``-p name:=value``: a list as a YAML (JSON) sequence, left out when
    empty (an empty array has no type on the command line), anything else as its text.  A
    ``namespace`` (``/r1``) moves the node and its (relative) topics; ``node_name`` renames the
    node (``-r __node:=NAME``: two classifier shards in one namespace need two names).  The
    params file's sections name the module's own node (``/**/classifier``), so a renamed node
    gets a copy of the file (in ``log_dir``) whose sections name it.
    """

    def __init__(self, module: str, params_file: Path, parameters: dict[str, object], env: dict[str, str],
                 log_dir: Path, namespace: str = "", node_name: str = ""):
        self.name = node_name or module.removesuffix("_node")
        self.log_path = log_dir / f"{self.name}{namespace.replace('/', '_')}.log"
        self.killed = False
        if node_name:
            params_file = renamed_params_file(params_file, module.removesuffix("_node"), node_name, log_dir)
        command = [sys.executable, "-m", f"activeclass_ros.nodes.{module}", "--ros-args", "--params-file",
                   str(params_file)]
        if namespace:
            command += ["-r", f"__ns:={namespace}"]
        if node_name:
            command += ["-r", f"__node:={node_name}"]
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

    def kill(self) -> None:
        """SIGKILL (a crash, as the field has them), and wait for it; :attr:`killed` says so after."""
        self.killed = True
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=10)

    def stop(self) -> None:
        """SIGINT (a clean rclpy shutdown), then SIGKILL if it does not exit in time."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def classifier_processes(shards: int, params_file: Path, parameters: dict, env: dict, log_dir: Path
                         ) -> list[NodeProcess]:
    """One classifier, or ``shards`` of them (``classifier_0`` ...), each owning a stable hash share
    of the target ids (parameters ``shard_index`` and ``shard_count``)."""
    if shards == 1:
        return [NodeProcess("classifier_node", params_file, parameters, env, log_dir)]
    return [NodeProcess("classifier_node", params_file, {**parameters, "shard_index": k, "shard_count": shards},
                        env, log_dir, node_name=f"classifier_{k}") for k in range(shards)]
