"""Episode driver: the evaluator of ``activeclass demo`` and the node tests.

Starts episodes through ``activeclass/reset_episode`` and records, in an
:class:`~activeclass_ros.online.episode_log.EpisodeLog`, the ground truth, every observation and action
stamp and every decision (with a ``keystore``: only authentic decisions and ground truth, checked
with the public keys, :mod:`.trust`; observations and actions give only the latency stamps and
are not checked, so the evaluator does not load the loop it measures).  It spins its own context and executor, so it can live inside a
command-line process or a test.
"""

from __future__ import annotations

import time
from typing import Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from activeclass_msgs.msg import ClassificationDecision, GroundTruth, PlannedAction, TargetObservation
from activeclass_msgs.srv import ResetEpisode

from ..online.episode_log import EpisodeLog
from . import ros_interface as ri
from .messages import decision_outcome, seconds
from .processes import DriverError
from .trust import TRUST_SPECS, NodeTrust

#: Seconds per executor wait while waiting for something.
SPIN_STEP = 0.02

#: Seconds :meth:`IsolatedNode.settle` waits by default after this side sees its matches.
SETTLE = 0.5

#: Seconds between two looks at the graph for nodes the driver did not start.
GRAPH_CHECK_PERIOD = 0.25


class IsolatedNode:
    """Context manager: a node ``name`` with its own context and executor on ROS domain ``domain_id``.

    It lives inside any process (a command, a test) beside other rclpy users;
    :meth:`spin_until` calls :meth:`check_alive` while it waits (a no-op here).
    """

    def __init__(self, name: str, domain_id: int, namespace: str = ""):
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node(name, namespace=namespace, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def check_alive(self) -> None:
        """Raise while waiting when something waited on has died (subclasses)."""

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``done()`` or ``timeout`` seconds; whether ``done()`` became true."""
        end = time.monotonic() + timeout
        while not done():
            if time.monotonic() > end:
                return False
            self.check_alive()
            self.executor.spin_once(timeout_sec=SPIN_STEP)
        return True

    def settle(self, seconds: float = SETTLE) -> None:
        """Spin ``seconds`` after this side has seen a match, so the remote side matches too.

        A match seen here is this side's: a remote writer (a publisher, a service's response)
        matches this node's reader when *its* participant learns of it, which on a loaded machine
        can come later.  Until then a volatile message is not sent here and a service response is
        dropped.
        """
        self.spin_until(lambda: False, seconds)


def node_names(node: Node) -> list[str]:
    """The fully qualified names of the nodes on ``node``'s graph, ``node`` itself left out once, and
    hidden nodes (``_`` names: ``ros2`` command-line tools looking on) too."""
    names = [f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
             if not name.startswith("_")]
    if node.get_fully_qualified_name() in names:
        names.remove(node.get_fully_qualified_name())
    return names


def foreign_nodes(names: list[str], expected: tuple[str, ...]) -> list[str]:
    """The nodes of ``names`` that are not the ``expected`` ones: another name, or a second of one."""
    seen: list[str] = []
    foreign = []
    for name in names:
        if name not in expected:
            foreign.append(name)
        elif name in seen:
            foreign.append(f"{name} (a second one)")
        seen.append(name)
    return foreign


def domain_nodes(domain_id: int, seconds: float) -> list[str]:
    """The nodes another process runs on ROS domain ``domain_id``, as discovery finds them within
    ``seconds`` (sooner when one shows up); empty for a free domain."""
    with IsolatedNode("activeclass_domain_probe", domain_id) as probe:
        probe.spin_until(lambda: node_names(probe.node), seconds)
        return node_names(probe.node)


class EpisodeDriver(IsolatedNode):
    """Context manager: a node on ``domain_id`` that runs and records episodes.

    ``check_alive()`` is called while waiting; it raises when a node process has died.  The
    driver's ``namespace`` is that of the nodes it drives (their topics are relative).  With
    ``expected_nodes`` (fully qualified names) the domain is the driver's alone: a node of
    another name, or a second node of one of those names, on the graph while it waits is a
    :class:`DriverError` ("ROS domain N is in use"), looked for every :data:`GRAPH_CHECK_PERIOD`
    seconds -- the claim of :func:`~activeclass_ros.nodes.processes.claim_domain` kept for the
    whole run.
    """

    def __init__(self, domain_id: int, check_alive: Callable[[], object] = lambda: None, namespace: str = "",
                 expected_nodes: tuple[str, ...] | None = None, keystore: str = ""):
        super().__init__("episode_driver", domain_id, namespace)
        self.domain_id = domain_id
        self.check_nodes = check_alive
        self.expected_nodes = expected_nodes
        self.graph_checked = 0.0
        self.log = EpisodeLog()
        node = self.node
        # with a keystore, the outcome callbacks get only authentic messages (checked with the public keys)
        trust = NodeTrust(node, {**{s.name: s.default for s in TRUST_SPECS}, "keystore": keystore}, signs=False,
                          quiet=not keystore)
        self.reset_client = node.create_client(ResetEpisode, ri.RESET_EPISODE_SERVICE)
        self.observation_sub = node.create_subscription(TargetObservation, ri.OBSERVATION_TOPIC,
                                                        self._on_observation, ri.OBSERVATION_QOS)
        self.action_sub = node.create_subscription(PlannedAction, ri.ACTION_TOPIC, self._on_action, ri.ACTION_QOS)
        trust.subscription(ClassificationDecision, ri.DECISION_TOPIC, self._on_decision, ri.DECISION_QOS)
        trust.subscription(GroundTruth, ri.GROUND_TRUTH_TOPIC, self._on_truth, ri.GROUND_TRUTH_QOS)

    def check_alive(self) -> None:
        """Raise when a node the driver did not start joined its domain, or a node process died (the
        domain first, also for a dead node: a namesake makes the driver's own node refuse to run)."""
        now = time.monotonic()
        if self.expected_nodes is not None and now >= self.graph_checked + GRAPH_CHECK_PERIOD:
            self.graph_checked = now
            self._check_domain()
        try:
            self.check_nodes()
        except DriverError:
            if self.expected_nodes is not None:
                self._check_domain()
            raise

    def _check_domain(self) -> None:
        foreign = foreign_nodes(node_names(self.node), self.expected_nodes)
        if foreign:
            raise DriverError(f"ROS domain {self.domain_id} is in use: {', '.join(foreign[:5])} joined it during the "
                              "run, not started here, and its messages would mix with these; stop it or choose "
                              "another --domain-id")

    # ------------------------------------------------------------------ callbacks
    def _on_observation(self, msg: TargetObservation) -> None:
        self.log.observation(msg.target_id, msg.episode, msg.step, seconds(msg.header.stamp))

    def _on_action(self, msg: PlannedAction) -> None:
        self.log.action(msg.target_id, msg.episode, msg.step, seconds(msg.header.stamp), msg.planning_time,
                        msg.simulations)

    def _on_decision(self, msg: ClassificationDecision) -> None:
        self.log.decision(msg.target_id, msg.episode, msg.attribute, msg.value, decision_outcome(msg), msg.steps,
                          msg.cost)

    def _on_truth(self, msg: GroundTruth) -> None:
        self.log.truth(msg.target_id, msg.episode, dict(zip(msg.attribute_names, msg.attribute_values)), msg.model_name)

    # ------------------------------------------------------------------ waiting
    def wait_until_ready(self, timeout: float, settle: float = SETTLE, classifiers: int = 1) -> None:
        """Until the simulator's service and the action publishers of ``classifiers`` classifiers (shards)
        are matched, then :meth:`settle` ``settle`` seconds for the classifiers' and simulator's side of them."""
        ready = self.spin_until(lambda: self.reset_client.service_is_ready()
                                and self.action_sub.get_publisher_count() >= classifiers
                                and self.observation_sub.get_publisher_count() > 0, timeout)
        if not ready:
            raise DriverError(f"the simulator and classifier nodes did not come up within {timeout:g} s")
        self.settle(settle)

    def wait_for_recorder(self, timeout: float, settle: float = SETTLE) -> None:
        """Until a recorder node subscribes to every interface topic, then :meth:`settle` ``settle``
        seconds so the publishers match it before the first message."""
        from ..nodes.recorder_node import recorder_subscribed

        if not self.spin_until(lambda: recorder_subscribed(self.node), timeout):
            raise DriverError(f"the recorder node did not subscribe within {timeout:g} s")
        self.settle(settle)

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: int = -1, true_model: str = "", episode: int = 0, timeout: float = 10.0
              ) -> ResetEpisode.Response:
        future = self.reset_client.call_async(ResetEpisode.Request(seed=seed, true_model=true_model, episode=episode))
        if not self.spin_until(future.done, timeout):
            service = self.node.resolve_service_name(ri.RESET_EPISODE_SERVICE)
            raise DriverError(f"no answer from {service} within {timeout:g} s")
        return future.result()

    def run_episode(self, target_ids: tuple[str, ...], timeout: float, **reset_args) -> int:
        """Start one episode and wait for every target's decision; its number."""
        response = self.reset(**reset_args)
        if not response.success:
            raise DriverError(f"reset refused: {response.message}")
        for target_id in target_ids:
            self.log.expect(target_id, response.episode)
        self.spin_until(lambda: all(self.log.decided(t, response.episode) for t in target_ids), timeout)
        return response.episode

    def run_episodes(self, count: int, target_ids: tuple[str, ...], timeout: float) -> EpisodeLog:
        for _ in range(count):
            self.run_episode(target_ids, timeout)
        return self.log
