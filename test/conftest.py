"""Fixtures shared by the test modules."""

from __future__ import annotations

import os
import random

import pytest

from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.explicit_problem import ExplicitProblem
from activeclass_ros.core.model_file import load_model_file
from activeclass_ros.domains.scenarios import config_dir
from activeclass_ros.nodes.processes import NodeProcess, isolated_environment


@pytest.fixture(scope="module")
def medical() -> ExplicitProblem:
    """The paper's medical example (config/models/medical.yaml)."""
    return ExplicitProblem(*load_model_file(config_dir() / "models" / "medical.yaml"))


@pytest.fixture(scope="module")
def medical_exact(medical):
    """Its exact solution (mu* = 0.7588255 at H = 6)."""
    return solve_exact(medical)


@pytest.fixture
def domain(monkeypatch) -> int:
    """A random ROS domain for this test, joined by the test process and the nodes it starts."""
    domain_id = random.randint(1, 101)
    for key, value in isolated_environment(domain_id).items():
        monkeypatch.setenv(key, value)
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    monkeypatch.delenv("ROS_STATIC_PEERS", raising=False)
    return domain_id


@pytest.fixture
def start(tmp_path, domain):
    """``start("simulator", scenario=...)``: a node process (in ``namespace="/r1"``, named ``node_name``
    if given), stopped (SIGINT) after the test, when it must exit cleanly (unless the test killed it)."""
    started: list[NodeProcess] = []

    def launch(name: str, namespace: str = "", node_name: str = "", **overrides) -> NodeProcess:
        node = NodeProcess(f"{name}_node", config_dir() / "params" / f"{name}.yaml", overrides, dict(os.environ),
                           tmp_path, namespace=namespace, node_name=node_name)
        started.append(node)
        return node

    yield launch
    for node in started:
        node.stop()
        assert node.killed or node.process.returncode == 0, f"{node.name} did not shut down cleanly:\n{node.tail()}"


@pytest.fixture
def planning_loops():
    """``start(settings=PlannerSettings("exact"), problem=intruder, **loop_options)``: a started
    :class:`~activeclass_ros.online.planning_loop.PlanningLoop` and its recording output
    (loop_helpers.RecordingOutput); every loop is stopped after the test."""
    from activeclass_ros.core.solvers import PlannerSettings
    from activeclass_ros.domains.scenarios import load_problem
    from activeclass_ros.online.planning_loop import PlanningLoop
    from loop_helpers import RecordingOutput

    loops, problems = [], {}

    def start(settings=PlannerSettings("exact"), problem=None, **options):
        problem = problem or problems.setdefault("intruder", load_problem("intruder"))
        out = RecordingOutput()
        loop = PlanningLoop(problem, settings, out, **options)
        out.loop = loop
        loop.start()
        loops.append(loop)
        return loop, out

    yield start
    for loop in loops:
        loop.stop()

