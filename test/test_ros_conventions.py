"""ROS 2 conventions across real processes: namespaces, live parameters, lifecycle, diagnostics,
markers, /clock, the launch file (docs/ros.md).

Every test gets its own random ``ROS_DOMAIN_ID`` with discovery limited to this host
(the ``domain`` and ``start`` fixtures of test_nodes.py).
"""

from __future__ import annotations

import os

import pytest

import rclpy  # noqa: F401 - pinned ROS 2 wheels: fail, never skip

from activeclass_ros.cli.demo import NodeProcess
from activeclass_ros.cli.episode_driver import EpisodeDriver
from activeclass_ros.nodes import ros_interface as ri

from test_nodes import PARAMS, domain  # noqa: F401 - the fixture

pytestmark = pytest.mark.ros


@pytest.fixture
def start_in(tmp_path, domain):  # noqa: F811
    """``start_in("/r1", "simulator", scenario=...)``: a node process in a namespace, stopped after the test."""
    started: list[NodeProcess] = []

    def launch(namespace: str, name: str, **overrides) -> NodeProcess:
        node = NodeProcess(f"{name}_node", PARAMS / f"{name}.yaml", overrides, dict(os.environ), tmp_path,
                           namespace=namespace)
        started.append(node)
        return node

    yield launch
    for node in started:
        node.stop()
        assert node.process.returncode == 0, f"{node.name} did not shut down cleanly:\n{node.tail()}"


# ------------------------------------------------------------------------------ namespaces
def test_two_namespaced_pairs_on_one_domain_run_independently(domain, start_in):  # noqa: F811
    """/r1 plays medical target a0, /r2 medical target b0 with another true model: each driver sees
    only its own pair's traffic, and every name resolves under its namespace."""
    nodes = {ns: [start_in(ns, "simulator", scenario="medical", target_ids=[target], true_model=model),
                  start_in(ns, "classifier", scenario="medical", planner="exact")]
             for ns, target, model in (("/r1", "a0", "d1"), ("/r2", "b0", "d2"))}
    logs = {}
    for ns, target in (("/r1", "a0"), ("/r2", "b0")):
        with EpisodeDriver(domain, lambda: [n.check_alive() for n in nodes[ns]], namespace=ns) as driver:
            driver.wait_until_ready(60.0)
            logs[ns] = driver.run_episodes(2, (target,), timeout=20.0)
            names = [f"{ns}/{topic.name}" for topic in ri.TOPICS]  # every topic under the namespace
            assert driver.spin_until(lambda: all(driver.node.get_publishers_info_by_topic(n) for n in names), 10.0)
            assert f"{ns}/{ri.RESET_EPISODE_SERVICE}" in dict(driver.node.get_service_names_and_types())
            assert not any(name.startswith("/activeclass/") for name, _ in driver.node.get_topic_names_and_types())
    for ns, target, model in (("/r1", "a0", "d1"), ("/r2", "b0", "d2")):
        log = logs[ns]
        assert log.summary()["outcomes"]["TIMEOUT"] == 0
        assert {t for t, _ in log.truths} == {t for t, _ in log.results} == {target}  # nothing of the other pair
        assert set(log.true_models.values()) == {model}
