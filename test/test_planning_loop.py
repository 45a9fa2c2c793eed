"""The classifier's planning loop (online/planning_loop.py) and the simulator's re-send clock, without ROS."""

from __future__ import annotations

import dataclasses
import time

import pytest

from activeclass_ros.core.outcome import Outcome
from activeclass_ros.core.solvers import PlannerSettings
from activeclass_ros.domains.scenarios import load_problem
from activeclass_ros.online.planning_loop import PlanningLoop, arrival_of
from activeclass_ros.online.resend import ResendClock
from activeclass_ros.online.simulation import SimulatedTarget
from activeclass_ros.online.tracking import BeliefStatus

from loop_helpers import RecordingOutput, arrival_now


@pytest.fixture(scope="module")
def intruder():
    return load_problem("intruder")


def test_every_target_of_a_burst_gets_its_action_by_the_shared_deadline(planning_loops, intruder):
    """Twenty step-0 reports at once, each plan wanting far more simulations than the deadline
    allows: earliest deadline first (here: arrival order) in shares of the time left, so every
    action is out by about the deadline counted from its report's arrival, not 20 deadlines later."""
    deadline, slack = 0.5, 0.25  # slack: a loaded machine's scheduling, not the planner's budget
    loop, out = planning_loops(PlannerSettings("mcts", samples=10**7, seed=3, time_limit=deadline), max_targets=40)
    loop.warm_up()
    arrivals = [arrival_now(SimulatedTarget(intruder, f"t{k}", intruder.horizon).reset(0, seed=k, true_model=k % 2))
                for k in range(20)]
    for arrival in arrivals:
        loop.submit(arrival)
    assert out.wait(lambda: len(out.answers) == 20), out.logs
    assert [a.target_id for a in out.actions] == [f"t{k}" for k in range(20)]
    sent = {a.report.target_id: a.perf for a in arrivals}
    for target_id, _, step, action, planner, at in out.actions:
        assert step == 0 and action is not None and planner == "mcts"
        assert 0 < at - sent[target_id] <= deadline + slack
    stats = loop.stats_copy()
    assert stats.decisions == 20 and stats.open_targets == 20 and len(stats.latencies) == 20
    assert min(stats.simulations) > 0 and max(stats.simulations) < 10**7


def test_a_rejected_report_is_answered_counted_and_changes_nothing(planning_loops, intruder):
    loop, out = planning_loops()
    world = SimulatedTarget(intruder, "t0", intruder.horizon)
    loop.submit(arrival_now(world.reset(0, seed=1, true_model=0)))
    assert out.wait(lambda: out.actions)
    belief_before = loop.tracker.sessions["t0"].node
    loop.submit(arrival_now(dataclasses.replace(world.step(out.actions[-1].action), step=5)))  # a skipped step
    assert out.wait(lambda: len(out.beliefs) == 2)
    assert out.beliefs[-1][1] == BeliefStatus.REJECTED and "skips" in out.beliefs[-1][2]
    assert loop.tracker.sessions["t0"].node is belief_before
    assert loop.stats_copy().rejected == 1 and len(out.actions) == 1
    assert any(level == "warning" and "rejected observation" in text for level, text in out.logs)


def test_the_inbox_drops_the_oldest_when_full_and_counts_them(intruder):
    out = RecordingOutput()
    loop = PlanningLoop(intruder, PlannerSettings("exact"), out, max_targets=1)  # not started: nothing is taken
    out.loop = loop
    report = SimulatedTarget(intruder, "t0", intruder.horizon).reset(0, seed=1, true_model=0)
    for k in range(loop.inbox_limit + 7):
        loop.submit(arrival_now(dataclasses.replace(report, episode=k)))
    assert loop.stats_copy().dropped == 7
    assert sum("observation(s) dropped (the planning queue is full)" in text for _, text in out.logs) == 7
    loop.start()
    try:  # what stayed is the newest: its last episode wins
        assert out.wait(lambda: len(out.answers) == loop.inbox_limit)
        assert loop.tracker.sessions["t0"].episode == loop.inbox_limit + 6
    finally:
        loop.stop()


def test_a_retune_applies_from_the_next_decision(planning_loops, intruder):
    loop, out = planning_loops()
    world = SimulatedTarget(intruder, "t0", intruder.horizon)
    loop.submit(arrival_now(world.reset(0, seed=2, true_model=1)))
    assert out.wait(lambda: out.actions)
    loop.retune(PlannerSettings("heuristic", seed=1), intruder)  # the intruder has no default policy
    assert out.wait(lambda: any("retune refused, still planning with exact" in text for _, text in out.logs))
    loop.retune(PlannerSettings("mcts", samples=50, seed=1), intruder)
    loop.submit(arrival_now(world.step(out.actions[-1].action)))
    assert out.wait(lambda: len(out.answers) == 2), out.logs
    if loop.tracker.sessions["t0"].is_open:  # the step did not end the episode: it was planned
        assert [a.planner for a in out.actions] == ["exact", "mcts"], out.logs
    assert any("planning with mcts, 50 samples" in text for _, text in out.logs), out.logs


def test_a_silent_session_expires_with_an_aborted_decision(planning_loops, intruder):
    loop, out = planning_loops(session_timeout=0.2)
    loop.submit(arrival_now(SimulatedTarget(intruder, "t0", intruder.horizon).reset(0, seed=1, true_model=0)))
    assert out.wait(lambda: out.decisions, timeout=10.0)
    decision = out.decisions[0]
    assert decision.outcome == Outcome.ABORTED and "no report for 0.2 s" in decision.detail
    assert loop.stats_copy().decided == 1


def test_a_plan_that_raises_is_counted_and_the_report_still_answered(planning_loops, intruder):
    loop, out = planning_loops()

    def broken(node, deadline=None):
        raise RuntimeError("planner bug")

    loop.submit(arrival_now(SimulatedTarget(intruder, "t0", intruder.horizon).reset(0, seed=1, true_model=0)))
    assert out.wait(lambda: out.actions)
    loop.tracker.sessions["t0"].planner.plan = broken
    loop.submit(arrival_now(SimulatedTarget(intruder, "t0", intruder.horizon).reset(1, seed=1, true_model=0)))
    assert out.wait(lambda: len(out.answers) == 2)
    assert loop.stats_copy().failures == 1 and len(out.actions) == 1
    assert any(level == "error" and "planner bug" in text for level, text in out.logs)


def test_arrival_of_uses_the_middleware_reception_stamp(intruder):
    report = SimulatedTarget(intruder, "t0", intruder.horizon).reset(0, seed=1, true_model=0)
    received = time.time_ns() - 200_000_000  # 0.2 s ago
    arrival = arrival_of(report, "msg", {"received_timestamp": received})
    assert arrival.received_ns == received and arrival.msg == "msg"
    assert time.perf_counter() - arrival.perf == pytest.approx(0.2, abs=0.05)
    future = arrival_of(report, "msg", {"received_timestamp": time.time_ns() + 10**10})
    assert time.perf_counter() - future.perf < 0.05


def test_the_resend_clock_names_the_silent_undecided_targets():
    now = [0.0]
    clock = ResendClock(2.0, clock=lambda: now[0])
    clock.touch("a")
    clock.touch("b")
    now[0] = 1.5
    clock.touch("b")  # answered
    now[0] = 2.5
    assert clock.due(["a", "b", "never-sent"]) == ["a"] and clock.resent == 1
    clock.forget("a")
    assert clock.due(["a", "b"]) == []
    now[0] = 4.0
    assert clock.due(["b"]) == ["b"] and clock.resent == 2
    assert ResendClock(0.0, clock=lambda: now[0]).due(["b"]) == []  # 0: never


def test_a_clock_jump_back_ends_the_open_episodes_after_the_reports_before_it(planning_loops, intruder):
    loop, out = planning_loops()
    world = SimulatedTarget(intruder, "t0", intruder.horizon)
    loop.submit(arrival_now(dataclasses.replace(world.reset(0, seed=1, true_model=0), stamp=500.0)))
    loop.clock_jumped(-12.34)
    assert out.wait(lambda: out.decisions), out.logs
    [decision] = out.decisions
    assert decision.outcome == Outcome.ABORTED and decision.detail == "clock jumped back 12.3 s"
    assert any("stamp checks start afresh" in text for _, text in out.logs)
    # the loop goes on: the next episode, with stamps from the jumped-back clock, is planned
    before = len(out.actions)  # 0 or 1: the jump may come before the first plan
    loop.submit(arrival_now(dataclasses.replace(world.reset(1, seed=2, true_model=0), stamp=488.0)))
    assert out.wait(lambda: len(out.actions) == before + 1), out.logs
    assert loop.stats_copy().decided == 1


def test_a_paused_loop_publishes_nothing_and_expires_nothing(planning_loops, intruder):
    """Deactivated (paused) for longer than session_timeout: no decision goes into the void; after
    resume the session is still open and its re-sent report gets its action."""
    loop, out = planning_loops(session_timeout=0.3)
    world = SimulatedTarget(intruder, "t0", intruder.horizon)
    report = world.reset(0, seed=1, true_model=0)
    loop.submit(arrival_now(report))
    assert out.wait(lambda: out.actions)
    loop.pause()
    published = len(out.actions) + len(out.beliefs) + len(out.decisions)
    loop.submit(arrival_now(report))  # queued while paused
    loop.clock_jumped(-3.0)  # queued too: handled after resume
    assert not out.wait(lambda: len(out.actions) + len(out.beliefs) + len(out.decisions) > published, timeout=1.0)
    loop.resume()
    assert out.wait(lambda: len(out.beliefs) == 2 and out.decisions), out.logs
    assert len(out.actions) == 2  # the re-sent report got its action again
    assert [d.detail for d in out.decisions] == ["clock jumped back 3.0 s"]  # not "no report for 0.3 s"


def test_resent_reports_are_counted_as_duplicates_not_rejections(planning_loops, intruder):
    loop, out = planning_loops()
    report = SimulatedTarget(intruder, "t0", intruder.horizon).reset(0, seed=1, true_model=0)
    loop.submit(arrival_now(report))
    assert out.wait(lambda: out.actions)
    loop.submit(arrival_now(report))
    assert out.wait(lambda: len(out.actions) == 2)
    stats = loop.stats_copy()
    assert (stats.duplicates, stats.rejected) == (1, 0)
    assert not any(level == "warning" for level, _ in out.logs), out.logs


def test_sequence_gaps_count_what_each_publisher_skipped():
    from activeclass_ros.online.sequence_gaps import SequenceGaps

    gaps = SequenceGaps()
    assert gaps.see("/a", b"p1", 7, 100) == 0  # the first message of a publisher starts its count
    assert gaps.see("/a", b"p1", 8, 200) == 0
    assert gaps.see("/a", b"p2", 1, 250) == 0  # another publisher, its own numbers
    assert gaps.see("/a", b"p1", 12, 1_500_000_200) == 3
    assert gaps.see("/a", b"p1", 12, 1_500_000_300) == 0  # not past the last: no gap
    assert gaps.see("/b", b"p1", 5, 10) == 0 and gaps.see("/b", b"p1", 7, 20) == 1
    assert gaps.see("/a", b"p3", None, 30) == 0  # no sequence numbers from this middleware: nothing known
    assert gaps.lost == 4 and (gaps.topics["/a"].lost, gaps.topics["/a"].gaps) == (3, 1)
    assert gaps.describe() == ("/a: 3 message(s) lost in 1 gap(s) within 1.5 s; "
                               "/b: 1 message(s) lost in 1 gap(s) within 0.0 s")


def test_a_classifier_that_joins_gets_every_undecided_report_at_once():
    """A restarted classifier (or a new shard) need not wait out the timeout: more listeners than
    at the last look make every target already sent due now."""
    now = [0.0]
    clock = ResendClock(2.0, clock=lambda: now[0])
    assert clock.listeners(1)  # the first classifier (its step-0 reports go out as usual)
    clock.touch("a")
    clock.touch("b")
    now[0] = 0.5
    assert not clock.listeners(1) and clock.due(["a", "b", "never-sent"]) == []
    assert not clock.listeners(0)  # the classifier died: nothing due yet
    assert clock.listeners(1)  # a classifier joined
    assert clock.due(["a", "b", "never-sent"], everyone=True) == ["a", "b"] and clock.resent == 2

