"""Classifier shards: a stable hash share of the target ids per classifier process.

Unit tests of the share without ROS; then two classifier shards on one domain, as separate
processes: every target is planned by exactly one of them, and killing one costs only its own
targets.
"""

from __future__ import annotations

import time

import pytest

from activeclass_ros.core.solvers import PlannerSettings
from activeclass_ros.domains.scenarios import load_problem
from activeclass_ros.online.planning_loop import Arrival, PlanningLoop
from activeclass_ros.online.shards import Shard, shard_of
from activeclass_ros.online.simulation import SimulatedTarget

TARGETS = tuple(f"t{k}" for k in range(8))


def test_the_share_is_stable_and_covers_every_target_once():
    assert [shard_of(t, 2) for t in TARGETS] == [shard_of(t, 2) for t in TARGETS]
    assert shard_of("t0", 3) == __import__("zlib").crc32(b"t0") % 3  # the documented rule
    for count in (1, 2, 3, 5):
        shards = [Shard(k, count) for k in range(count)]
        assert all(sum(s.owns(t) for s in shards) == 1 for t in TARGETS + tuple(f"id-{k}" for k in range(200)))
    assert {shard_of(t, 2) for t in TARGETS} == {0, 1}  # the test targets use both shards
    with pytest.raises(ValueError, match="shard_index < shard_count"):
        Shard(2, 2)


def test_a_loop_leaves_other_shards_targets_alone_and_counts_them():
    problem = load_problem("intruder")

    class Quiet:
        def __getattr__(self, name):
            return lambda *args, **kwargs: None

    shard = Shard(0, 2)
    loop = PlanningLoop(problem, PlannerSettings("exact"), Quiet(), shard=shard)
    for target_id in TARGETS:
        report = SimulatedTarget(problem, target_id, problem.horizon).reset(0, seed=1, true_model=0)
        loop.submit(Arrival(report, time.perf_counter(), time.time_ns()))
    others = sum(not shard.owns(t) for t in TARGETS)
    assert loop.stats_copy().other_shard == others and len(loop._inbox) == len(TARGETS) - others


# ------------------------------------------------------------------------------ across processes
@pytest.mark.ros
def test_two_shards_plan_every_target_once_and_a_shard_restart_costs_only_its_targets(domain, start):
    from ros_helpers import Probe

    from activeclass_msgs.msg import ClassificationDecision

    from activeclass_ros.nodes import ros_interface as ri

    classifier = dict(scenario="intruder", planner="mcts", samples=200, deadline=0.2, shard_count=2)
    shards = [start("classifier", node_name=f"classifier_{k}", shard_index=k, **classifier) for k in range(2)]
    decisions: dict[tuple[str, str, int], ClassificationDecision] = {}
    with Probe(domain) as probe:
        probe.node.create_subscription(ClassificationDecision, ri.DECISION_TOPIC,
                                       lambda d: decisions.__setitem__((d.run_id, d.target_id, d.episode), d),
                                       ri.DECISION_QOS)
        # the probe hears both shards' actions before the first report goes out
        assert probe.spin_until(lambda: probe.action_sub.get_publisher_count() >= 2, 60.0), (
            shards[0].tail() + shards[1].tail())
        probe.settle()
        start("simulator", scenario="intruder", target_ids=list(TARGETS), seed=5, auto_episodes=1000,
              min_subscribers=3, resend_timeout=1.0)

        def decided_episodes(target_id: str) -> int:
            return sum(1 for (_, t, _) in decisions if t == target_id)

        assert probe.spin_until(lambda: all(decided_episodes(t) >= 2 for t in TARGETS), 120.0), (
            shards[0].tail() + shards[1].tail())
        # no step of any target planned twice: one shard plans each (a re-sent report gets the same
        # plan again, word for word)
        plans: dict[tuple[str, int, int], set] = {}
        for a in probe.actions:
            plans.setdefault((a.target_id, a.episode, a.step), set()).add(
                (a.action, a.value_estimate, a.simulations, a.planning_time))
        assert plans and all(len(p) == 1 for p in plans.values()), [k for k, p in plans.items() if len(p) > 1][:5]
        # kill shard 0 mid-run and start it again: only its own targets lose an episode
        before = dict(decisions)
        shards[0].kill()
        start("classifier", node_name="classifier_0", shard_index=0, **classifier)
        assert probe.spin_until(lambda: all(decided_episodes(t) >= 2 + 3 for t in TARGETS), 120.0)
    new = {key: d for key, d in decisions.items() if key not in before}
    aborted = {d.target_id for d in new.values() if d.outcome == ClassificationDecision.ABORTED}
    assert not {t for t in aborted if shard_of(t, 2) == 1}, aborted  # shard 1 never noticed
    assert all(shard_of(a.target_id, 2) in (0, 1) for a in probe.actions)
