"""The ROS-free core of the nodes: report decoding, per-target tracking, simulation, outcomes."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from activeclass_ros.core.problem import Node
from activeclass_ros.core.solvers import PlannerSettings, make_planner
from activeclass_ros.online.reports import InvalidReport, ReportDecoder, TargetReport
from activeclass_ros.online.simulation import RejectedAction, Simulation, SimulatedTarget
from activeclass_ros.domains.scenarios import load_problem
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.online.episode_log import EpisodeLog
from activeclass_ros.online.tracking import BeliefStatus, Tracker


@pytest.fixture(scope="module")
def intruder():
    return load_problem("intruder")


@pytest.fixture(scope="module")
def medical():
    return load_problem("medical")


@pytest.fixture(scope="module")
def wildlife():
    return load_problem("wildlife")


def exact_tracker(problem, expected=()):
    return Tracker(problem, lambda target_id: make_planner(PlannerSettings("exact"), problem), expected)


def play(problem, tracker, sim, episodes):
    """Closed loop without ROS: every target of every episode until its decision."""
    decisions = []
    for _ in range(episodes):
        for report in sim.start_episode():
            while True:
                update = tracker.observe(report)
                assert update.status != BeliefStatus.REJECTED, update.detail
                if update.decision is not None:
                    decisions.append((update.decision, sim.targets[report.target_id].true_model))
                    sim.end_target(report.target_id, report.episode)
                    break
                report = sim.step(report.target_id, tracker.plan(report.target_id).action)
    return decisions


# ------------------------------------------------------------------------------ closed loop
@pytest.mark.parametrize("scenario", ["medical", "intruder"])
def test_closed_loop_decisions_match_the_truth(scenario):
    problem = load_problem(scenario)
    decisions = play(problem, exact_tracker(problem), Simulation(problem, ("a", "b"), problem.horizon, seed=3), 15)
    assert len(decisions) == 30
    classified = [(d, m) for d, m in decisions if d.outcome == Outcome.CLASSIFIED]
    correct = sum(d.value == problem.model_values[m][problem.task.attribute] for d, m in classified)
    assert len(classified) >= 15 and correct >= 0.75 * len(classified)
    for d, _ in decisions:
        assert d.steps <= problem.horizon and d.cost <= problem.cost_bound
        assert (d.value != "") == (d.outcome == Outcome.CLASSIFIED)


def test_targets_have_their_own_belief(intruder):
    tracker = exact_tracker(intruder)
    sim = Simulation(intruder, ("a", "b"), intruder.horizon, seed=1, true_model="human")
    a0, b0 = sim.start_episode()
    tracker.observe(a0), tracker.observe(b0)
    alarm = intruder.action_names.index("alarm")
    update = tracker.observe(sim.step("a", alarm))
    assert update.status == BeliefStatus.OK and update.belief.step == 1
    assert tracker.sessions["b"].node.step == 0
    np.testing.assert_allclose(tracker.sessions["b"].node.belief, intruder.priors)


# ------------------------------------------------------------------------------ rejections
def started(problem, target="t"):
    """A tracker with target ``t`` started in episode 0, and a true step-1 report for it."""
    tracker = exact_tracker(problem)
    world = SimulatedTarget(problem, target, problem.horizon)
    assert tracker.observe(world.reset(0, seed=5, true_model=0)).status == BeliefStatus.OK
    return tracker, world.step(0)


@pytest.mark.parametrize("change, message", [
    (dict(position=(math.nan, 0.0, 0.0)), "position"),
    (dict(sensor_position=(0.0, math.inf, 0.0)), "sensor_position"),
    (dict(row=8, col=0), "outside the 8x8 grid"),
    (dict(row=-3, col=2), "outside the 8x8 grid"),
    (dict(row=0, col=0), "not the cell of state"),
    (dict(state="r9c9"), "not a state"),
    (dict(state="nowhere"), "not a state"),
    (dict(last_action="dance"), "not an action"),
    (dict(observation="z"), "not an observation"),
    (dict(step=2), "step 2 skips"),
    (dict(episode=4), "episode 4 is not the current episode 0"),
    (dict(position=(3.5, 0.5, 0.0)), "position"),
    (dict(scenario="wildlife"), "this classifier runs 'intruder'"),
    (dict(target_id=""), "need 1 to 64 printable characters"),
    (dict(target_id="x" * 1_000_000), "need 1 to 64 printable characters"),
    (dict(state="r0c0", row=0, col=0, position=(0.5, 0.5, 0.0)), "impossible observation"),
])
def test_bad_reports_are_rejected_and_the_belief_kept(intruder, change, message):
    tracker, report = started(intruder)
    before = tracker.sessions["t"].node
    update = tracker.observe(dataclasses.replace(report, **change))
    assert update.status == BeliefStatus.REJECTED and message in update.detail
    assert not update.plan_next and update.decision is None
    assert tracker.sessions["t"].node is before
    # the session goes on with the next good report
    assert tracker.observe(report).status == BeliefStatus.OK


def test_repeated_steps_are_rejected(intruder):
    tracker, report = started(intruder)
    first = dataclasses.replace(report, step=0, last_action="", observation="")
    assert "step 0 repeated" in tracker.observe(first).detail
    assert tracker.observe(report).status == BeliefStatus.OK
    assert "step 1 repeated (re-sent report)" in tracker.observe(report).detail
    other = "r0c0" if report.state != "r0c0" else "r0c1"
    assert "step 1 repeated with other content" in tracker.observe(dataclasses.replace(
        report, state=other, row=-1, col=-1, position=(0.0, 0.0, 0.0))).detail
    assert "step 0 repeated" in tracker.observe(first).detail
    assert tracker.sessions["t"].node.step == 1


def test_unknown_target_has_no_belief_and_its_episode_is_aborted(intruder):
    tracker = exact_tracker(intruder)
    update = tracker.observe(TargetReport("ghost", 0, 3, "r7c7", last_action="observe", run_id="r1"))
    assert update.status == BeliefStatus.REJECTED and update.belief is None and not update.plan_next
    assert (update.decision.outcome, update.decision.run_id, update.decision.episode) == (Outcome.ABORTED, "r1", 0)
    assert "never arrived" in update.decision.detail and "ghost" not in tracker.sessions
    # the re-sent report gets the same answer; a step 0 of that episode is stale, of the next one starts it
    assert tracker.observe(TargetReport("ghost", 0, 3, "r7c7", last_action="observe", run_id="r1")).decision is not None
    assert "stale" in tracker.observe(TargetReport("ghost", 0, 0, "r7c7", run_id="r1")).detail
    assert tracker.observe(TargetReport("ghost", 1, 0, "r7c7", run_id="r1")).status == BeliefStatus.OK


def test_expected_targets_only(intruder):
    tracker = exact_tracker(intruder, expected=("t0",))
    report = SimulatedTarget(intruder, "t9", intruder.horizon).reset(0, seed=1, true_model=None)
    update = tracker.observe(report)
    assert update.status == BeliefStatus.REJECTED and "not one of the expected targets" in update.detail
    assert tracker.observe(dataclasses.replace(report, target_id="t0")).status == BeliefStatus.OK


def test_a_decided_episode_never_reopens_but_a_new_run_may_reuse_its_number(medical):
    tracker, _ = started(medical)
    for step in range(1, 6):
        update = tracker.observe(TargetReport("t", 0, step, "s1", last_action="a1"))
    assert update.decision is not None
    stale = tracker.observe(TargetReport("t", 0, 0, "s1"))
    assert stale.status == BeliefStatus.REJECTED and "never reopens" in stale.detail
    assert tracker.sessions["t"].decision is update.decision
    again = tracker.observe(TargetReport("t", 0, update.decision.steps, "s1", last_action="a1"))
    assert again.status == BeliefStatus.TERMINAL and again.decision is update.decision  # the deciding report re-sent
    restarted = tracker.observe(TargetReport("t", 0, 0, "s1", run_id="run-2"))  # a restarted simulator
    assert restarted.status == BeliefStatus.OK and restarted.superseded is None


def test_a_restarted_simulator_aborts_the_open_episode(intruder):
    tracker, report = started(intruder)
    step0 = SimulatedTarget(intruder, "t", intruder.horizon).reset(0, seed=1, true_model=1)
    update = tracker.observe(dataclasses.replace(step0, run_id="run-2"))
    assert update.status == BeliefStatus.OK and update.plan_next
    aborted = update.superseded
    assert (aborted.outcome, aborted.run_id, aborted.episode, aborted.value) == (Outcome.ABORTED, "", 0, "")
    assert "simulator restarted" in aborted.detail
    assert tracker.sessions["t"].run_id == "run-2"
    # the old run's reports are now of an episode this tracker no longer follows
    late = tracker.observe(report)
    assert late.status == BeliefStatus.REJECTED and tracker.sessions["t"].node.step == 0


def test_a_resent_report_gets_the_last_action_again(intruder):
    tracker, report = started(intruder)
    assert tracker.observe(report).plan_next
    planned = tracker.plan("t")
    update = tracker.observe(report)
    assert update.resend is planned and update.status == BeliefStatus.REJECTED and "re-sent" in update.detail
    assert tracker.sessions["t"].node.step == 1


def test_silent_open_episodes_expire(intruder):
    now = [0.0]
    tracker = Tracker(intruder, lambda target_id: make_planner(PlannerSettings("exact"), intruder), session_timeout=5.0,
                      clock=lambda: now[0])
    world = SimulatedTarget(intruder, "t", intruder.horizon)
    tracker.observe(world.reset(0, seed=5, true_model=0))
    now[0] = 4.0
    assert tracker.expire() == []
    now[0] = 9.5
    [decision] = tracker.expire()
    assert decision.outcome == Outcome.ABORTED and "no report for 5 s" in decision.detail
    assert tracker.expire() == [] and not tracker.sessions["t"].is_open


def test_sessions_are_bounded_and_evicted(intruder):
    tracker = Tracker(intruder, lambda target_id: make_planner(PlannerSettings("exact"), intruder), max_targets=2)
    world = SimulatedTarget(intruder, "t", intruder.horizon)
    first = world.reset(0, seed=5, true_model=0)
    for target in ("a", "b"):
        assert tracker.observe(dataclasses.replace(first, target_id=target)).plan_next
    refused = tracker.observe(dataclasses.replace(first, target_id="c"))
    assert refused.status == BeliefStatus.REJECTED and "max_targets (2) targets are open" in refused.detail
    ended = tracker.observe(dataclasses.replace(first, target_id="a", step=1, truncated=True, last_action="observe",
                                                state=world.step(0).state, row=-1, col=-1,
                                                position=(0.0, 0.0, 0.0), observation=""))
    assert ended.decision is not None
    assert tracker.observe(dataclasses.replace(first, target_id="c")).plan_next  # "a" evicted
    assert set(tracker.sessions) == {"b", "c"} and tracker.ended["a"] is ended.decision
    assert "never reopens" in tracker.observe(dataclasses.replace(first, target_id="a")).detail


def test_new_episode_restarts_from_the_prior(intruder):
    tracker, report = started(intruder)
    tracker.observe(report)
    assert tracker.observe(dataclasses.replace(report, episode=7, step=0, last_action="")).status == BeliefStatus.OK
    session = tracker.sessions["t"]
    assert (session.episode, session.node.step) == (7, 0)
    np.testing.assert_allclose(session.node.belief, intruder.priors)


def test_medical_transition_impossible_under_every_model(medical):
    tracker, report = started(medical)
    update = tracker.observe(dataclasses.replace(report, state="s3"))  # s1 -> s3 has probability 0
    assert update.status == BeliefStatus.REJECTED and "zero likelihood" in update.detail
    assert "cell (2, 2): model 'medical' has no grid" in tracker.observe(dataclasses.replace(report, row=2, col=2)).detail


# ------------------------------------------------------------------------------ outcomes
def test_episode_outcomes(medical):
    prior = medical.priors
    assert medical.outcome(Node(0, np.array([0.9, 0.1]))) == Outcome.CLASSIFIED
    assert medical.outcome(Node(2, prior)) == Outcome.UNSAFE
    assert medical.outcome(Node(0, prior, 0.0, medical.horizon)) == Outcome.HORIZON_REACHED
    assert medical.outcome(Node(1, prior, medical.cost_bound, 1)) == Outcome.OPEN  # a3 costs nothing


def test_cost_exhausted_outcome(intruder):
    start = intruder.initial_state
    assert intruder.outcome(Node(start, intruder.priors, intruder.cost_bound, 2)) == Outcome.COST_EXHAUSTED


def test_decision_and_terminal_after_it(medical):
    tracker, _ = started(medical)
    # s1 -a1-> s1 has probability 0.8 under d1, 0.6 under d2: a few such steps classify d1
    update = None
    for step in range(1, medical.horizon + 1):
        update = tracker.observe(TargetReport("t", 0, step, "s1", last_action="a1"))
        if update.decision is not None:
            break
    assert update.decision is not None and update.status == BeliefStatus.TERMINAL
    assert (update.decision.outcome, update.decision.value) == (Outcome.CLASSIFIED, "1")
    # a report of the decided episode, whatever its step, brings the decision again (the simulator
    # missed it): a duplicate, not a new decision
    for late_step in (step + 1, 1):
        late = tracker.observe(TargetReport("t", 0, late_step, "s1", last_action="a1"))
        assert late.status == BeliefStatus.TERMINAL and late.decision is update.decision and late.duplicate


@pytest.mark.parametrize("ended,why", [("truncated", "truncated it at its step limit"),
                                        ("terminated", "entered an unsafe state")])
def test_world_terminal_report_before_the_belief_ends_it_is_an_abort(intruder, ended, why):
    tracker, report = started(intruder)
    update = tracker.observe(dataclasses.replace(report, **{ended: True}))
    decision = update.decision
    assert decision is not None and decision.outcome in (Outcome.ABORTED, Outcome.CLASSIFIED)
    if decision.outcome == Outcome.ABORTED:
        assert decision.value == "" and f"world ended the episode at step 1 ({why})" in decision.detail


def test_terminated_and_truncated_are_kept_apart():
    """Gymnasium's split: reaching a terminal node is ``terminated``; being cut off (H, no
    decision in time, aborted) is ``truncated``; the report's one wire bit is either."""
    assert {o for o in Outcome if o.terminated} == {Outcome.CLASSIFIED, Outcome.UNSAFE, Outcome.COST_EXHAUSTED}
    assert {o for o in Outcome if o.truncated} == {Outcome.HORIZON_REACHED, Outcome.TIMEOUT, Outcome.ABORTED}
    assert TargetReport("t", 0, 1, "s", terminated=True).terminal and TargetReport("t", 0, 1, "s", truncated=True).terminal
    assert not TargetReport("t", 0, 1, "s").terminal


# ------------------------------------------------------------------------------ simulation
def test_simulation_episodes_and_actions(intruder):
    sim = Simulation(intruder, ("a", "b"), max_steps=3, seed=0)
    reports = sim.start_episode()
    assert [r.episode for r in reports] == [0, 0] and sim.active == {"a", "b"}
    with pytest.raises(RejectedAction, match="unknown target"):
        sim.check_action("c", 0, 0, "observe")
    with pytest.raises(RejectedAction, match="step 1"):
        sim.check_action("a", 0, 1, "observe")
    with pytest.raises(RejectedAction, match="unknown action"):
        sim.check_action("a", 0, 0, "shout")
    with pytest.raises(RejectedAction, match="episode 1 is not running"):
        sim.check_action("a", 1, 0, "observe")
    for step in range(3):
        report = sim.step("a", sim.check_action("a", 0, step, "observe"))
    assert report.terminal and sim.active == {"b"}  # max_steps reached (or S_green)
    assert report.truncated or report.terminated
    assert sim.last_reports["a"] is report and sim.undecided == {"a", "b"}  # "a" waits for its decision
    assert sim.end_target("b", 0) and not sim.end_target("b", 0) and not sim.active
    assert sim.end_target("a", 0) and not sim.undecided


def test_simulation_reports_carry_the_run_and_refuse_other_runs_actions(intruder):
    sim = Simulation(intruder, ("a",), max_steps=3, seed=0, run_id="run-1")
    [report] = sim.start_episode()
    assert report.run_id == "run-1"
    with pytest.raises(RejectedAction, match="action for run 'run-0', this is run 'run-1'"):
        sim.check_action("a", 0, 0, "observe", run_id="run-0")
    assert sim.step("a", sim.check_action("a", 0, 0, "observe", run_id="run-1")).run_id == "run-1"


def test_timer_mode_steps_with_queued_or_default_actions(intruder):
    sim = Simulation(intruder, ("a", "b"), max_steps=6, seed=0)
    sim.start_episode()
    alarm, observe = intruder.action_names.index("alarm"), intruder.action_names.index("observe")
    sim.queue("a", 0, alarm)
    sim.queue("b", 5, alarm)  # stale: b is at step 0
    reports = sim.step_all(default_action=observe)
    assert [(r.target_id, r.step, r.last_action) for r in reports] == [("a", 1, "alarm"), ("b", 1, "observe")]
    assert [r.last_action for r in sim.step_all(default_action=observe)] == ["observe", "observe"]


def test_episode_numbers_increase(medical):
    sim = Simulation(medical, ("a",), 6, seed=0)
    assert sim.start_episode()[0].episode == 0
    assert sim.start_episode(episode=5)[0].episode == 5
    assert sim.start_episode()[0].episode == 6
    with pytest.raises(ValueError, match="must increase"):
        sim.start_episode(episode=3)
    with pytest.raises(ValueError, match="true model 'd9'"):
        sim.start_episode(true_model="d9")


def test_simulation_is_reproducible_and_targets_differ(intruder):
    def run(seed):
        sim = Simulation(intruder, ("a", "b", "c", "d"), intruder.horizon, seed)
        paths = []
        for _ in range(3):
            sim.start_episode()
            models = tuple(t.true_model for t in sim.targets.values())
            moves = tuple(sim.step(tid, 0).state for tid in sorted(sim.active))
            paths.append((models, moves))
        return paths

    assert run(1) == run(1) != run(2)
    sim = Simulation(intruder, ("a",), intruder.horizon, seed=1)
    first = [sim.start_episode(seed=9) and sim.step("a", 1).state for _ in range(2)]
    assert first[0] == first[1]  # reset with a seed restarts the stream


def test_ground_truth_follows_the_true_model(intruder):
    sim = Simulation(intruder, ("a",), intruder.horizon, seed=0, true_model="animal")
    sim.start_episode()
    (truth,) = sim.ground_truth()
    assert (truth.target_id, truth.episode, truth.model_name, truth.attributes) == ("a", 0, "animal", {"class": "animal"})
    sim.start_episode(true_model="human")
    assert sim.ground_truth()[0].model_name == "human"


# ------------------------------------------------------------------------------ wildlife reports
def test_wildlife_reports_round_trip(wildlife):
    target = SimulatedTarget(wildlife, "survey", wildlife.horizon)
    decoder = ReportDecoder(wildlife)
    report = target.reset(0, seed=2, true_model=1)
    assert (report.row, report.col) == (-1, -1) and report.sensor_position != (0.0, 0.0, 0.0)
    assert decoder.decode(report).state == wildlife.initial_state
    for action in range(4):
        report = target.step(action)
        decoded = decoder.decode(report)
        assert (decoded.state, decoded.action) == (target.env.state, action)
        assert len(report.detections) == 2 and decoded.observation >= 0


def test_wildlife_bad_reports(wildlife):
    target = SimulatedTarget(wildlife, "survey", wildlife.horizon)
    decoder = ReportDecoder(wildlife)
    target.reset(0, seed=2, true_model=1)
    report = target.step(0)
    animal = report.detections[0]
    flipped = "other" if animal.observed_type == "kangaroo" else "kangaroo"
    bad = [
        dataclasses.replace(report, detections=(dataclasses.replace(animal, observed_type=flipped),) + report.detections[1:]),
        dataclasses.replace(report, detections=(dataclasses.replace(animal, distance=math.nan),) + report.detections[1:]),
        dataclasses.replace(report, detections=(dataclasses.replace(animal, position=(55.5, 0.5, 0.0)),) + report.detections[1:]),
        dataclasses.replace(report, state=report.state.replace("a1=", "a1=r99c99 x=")),
        dataclasses.replace(report, state=report.state[:-1] + ("N" if report.state[-1] in "EW" else "E")),  # wrong axis
        dataclasses.replace(report, observation=""),
    ]
    for case in bad:
        with pytest.raises(InvalidReport):
            decoder.decode(case)


# ------------------------------------------------------------------------------ evaluation
def test_episode_log_summary():
    log = EpisodeLog()
    for k, (value, outcome) in enumerate([("human", Outcome.CLASSIFIED), ("animal", Outcome.CLASSIFIED),
                                          ("", Outcome.UNSAFE)]):
        log.truth("t", k, {"class": "human"}, "human")
        log.decision("t", k, "class", value, outcome, steps=k + 1, cost=2.0 * k)
    log.truth("t", 3, {"class": "human"}, "human")
    log.expect("t", 3)  # never decided
    for step, (seen, acted) in enumerate([(1.0, 1.01), (2.0, 2.03), (3.0, 3.02)]):
        log.observation("t", 0, step, seen)
        log.action("t", 0, step, acted, 0.005, 100)
    log.observation("t", 0, 3, 4.0)  # the decision step has no action
    s = log.summary()
    assert s["episodes"] == 4 and s["decisions"] == 3 and s["mean_simulations"] == 100
    assert (s["correct_rate"], s["classified_rate"], s["wrong_rate"]) == (0.25, 0.5, 0.25)
    assert s["correct_ci90"] == pytest.approx([0.0579, 0.6438], abs=1e-4)  # Wilson, 1 of 4, z = 1.645
    assert s["outcomes"] == {"CLASSIFIED": 2, "UNSAFE": 1, "HORIZON_REACHED": 0, "COST_EXHAUSTED": 0,
                             "TIMEOUT": 1, "ABORTED": 0, "MODEL_MISMATCH": 0}
    assert s["mean_steps"] == 2.0 and s["mean_cost"] == 2.0  # the three decided episodes
    assert s["latency_p50"] == pytest.approx(0.02) and s["latency_max"] == pytest.approx(0.03)
    assert s["planning_time_p95"] == pytest.approx(0.005)
    assert s["per_model"] == {"human": {"episodes": 4, "classified_rate": 0.5, "correct_rate": 0.25}}


def test_constants_match_the_messages():
    from activeclass_msgs import msg
    from activeclass_ros.nodes.messages import DECISION_OUTCOMES, decision_outcome
    assert {o.name: c for o, c in DECISION_OUTCOMES.items()} == {
        "CLASSIFIED": msg.ClassificationDecision.CLASSIFIED, "UNSAFE": msg.ClassificationDecision.UNSAFE,
        "COST_EXHAUSTED": msg.ClassificationDecision.COST_EXHAUSTED,
        "HORIZON_REACHED": msg.ClassificationDecision.HORIZON_REACHED, "ABORTED": msg.ClassificationDecision.ABORTED,
        "MODEL_MISMATCH": msg.ClassificationDecision.ABORTED}  # no constant of its own: the name tells
    for outcome, constant in DECISION_OUTCOMES.items():
        assert decision_outcome(msg.ClassificationDecision(outcome=constant, outcome_name=outcome.name)) == outcome
    assert decision_outcome(msg.ClassificationDecision(outcome=msg.ClassificationDecision.ABORTED)) == Outcome.ABORTED
    assert (BeliefStatus.OK, BeliefStatus.REJECTED, BeliefStatus.TERMINAL) == (
        msg.Belief.STATUS_OK, msg.Belief.STATUS_REJECTED, msg.Belief.STATUS_TERMINAL)


def test_only_a_few_decided_sessions_keep_their_planner(intruder, monkeypatch):
    import activeclass_ros.online.tracking as tracking
    monkeypatch.setattr(tracking, "IDLE_PLANNERS", 2)
    built = []
    tracker = Tracker(intruder, lambda target_id: built.append(target_id) or make_planner(PlannerSettings("exact"), intruder))
    world = SimulatedTarget(intruder, "w", intruder.horizon)
    start = world.reset(0, seed=5, true_model=0)
    end = dataclasses.replace(world.step(0), truncated=True)
    for target in ("a", "b", "c"):
        tracker.observe(dataclasses.replace(start, target_id=target))
        assert tracker.observe(dataclasses.replace(end, target_id=target)).decision is not None
    assert [tracker.sessions[t].planner is not None for t in "abc"] == [False, True, True]
    tracker.observe(dataclasses.replace(start, target_id="a", episode=1))  # "a" comes back: a new planner
    tracker.observe(dataclasses.replace(start, target_id="b", episode=1))  # "b" kept its own
    assert built == ["a", "b", "c", "a"] and tracker.sessions["a"].planner is not None


# ------------------------------------------------------------------------------ live parameters
def test_retune_applies_new_thresholds_and_planners_from_the_next_step(intruder):
    """Tracker.retune (the classifier's runtime parameters): the open episode keeps its belief, is
    judged by the new task from its next report on and plans with a new planner; a decided
    session gets its new planner at its next episode."""
    built: list[str] = []

    def planner_of(target_id):
        built.append(target_id)
        return make_planner(PlannerSettings("exact"), tracker.problem)

    tracker = Tracker(intruder, planner_of)
    sim = Simulation(intruder, ("open", "done"), intruder.horizon, seed=2, true_model="human")
    open_start, done_start = sim.start_episode()
    tracker.observe(open_start)
    tracker.observe(done_start)
    tracker.sessions["done"].finish(Outcome.ABORTED, "for the test")
    old_planner, belief = tracker.sessions["open"].planner, tracker.sessions["open"].node.belief.copy()
    lenient = load_problem("intruder", {"thresholds.human": 0.51, "thresholds.animal": 0.51})
    tracker.retune(lenient)
    assert built == ["open", "done", "open"]  # only the open session got a new planner now
    assert tracker.sessions["open"].planner is not old_planner and tracker.sessions["done"].planner is None
    np.testing.assert_array_equal(tracker.sessions["open"].node.belief, belief)
    update = tracker.observe(sim.step("open", tracker.plan("open").action))
    assert update.belief.thresholds == (0.51, 0.51)  # the snapshot reports the new task
    assert tracker.problem is lenient and tracker.sessions["done"].problem is lenient


def test_a_clock_jump_back_aborts_the_open_episodes_and_resets_the_stamp_checks(intruder):
    tracker, report = started(intruder)
    assert tracker.observe(dataclasses.replace(report, stamp=100.0)).status == BeliefStatus.OK
    assert tracker.clock_jumped(0.5) == []  # forward, below session_timeout (None: never)
    [decision] = tracker.clock_jumped(-12.34)
    assert (decision.outcome, decision.episode, decision.detail) == (Outcome.ABORTED, 0, "clock jumped back 12.3 s")
    assert not tracker.sessions["t"].is_open and tracker.sessions["t"].stamp == 0.0
    # the next episode's reports carry the jumped-back stamps, and are accepted
    step0 = SimulatedTarget(intruder, "t", intruder.horizon).reset(1, seed=2, true_model=0)
    assert tracker.observe(dataclasses.replace(step0, stamp=0.25)).status == BeliefStatus.OK
    assert tracker.clock_jumped(-1.0) == [tracker.sessions["t"].decision]  # it too
    assert tracker.clock_jumped(-1.0) == []  # nothing open


def test_a_forward_jump_beyond_session_timeout_or_a_new_time_source_aborts_too(intruder):
    tracker = Tracker(intruder, lambda target_id: make_planner(PlannerSettings("exact"), intruder),
                      session_timeout=10.0)
    world = SimulatedTarget(intruder, "t", intruder.horizon)
    tracker.observe(world.reset(0, seed=5, true_model=0))
    assert tracker.clock_jumped(9.0) == []
    [decision] = tracker.clock_jumped(42.0)
    assert decision.detail == "clock jumped forward 42.0 s (more than session_timeout 10 s)"
    tracker.observe(world.reset(1, seed=5, true_model=0))
    [decision] = tracker.clock_jumped(3.0, "sim time (use_sim_time: /clock)")
    assert decision.detail == "the clock changed to sim time (use_sim_time: /clock)" and decision.episode == 1


def test_a_stamp_going_back_ends_the_episode_and_the_next_one_starts_afresh(intruder):
    """A report stamped before the last one of its open episode: the sender's clock went back (its
    later reports would all be older), so the episode ends ABORTED at once, the belief unchanged;
    the next episode is not checked against the old stamps."""
    tracker, report = started(intruder)
    assert tracker.observe(dataclasses.replace(report, stamp=50.0)).status == BeliefStatus.OK
    before = tracker.sessions["t"].node
    update = tracker.observe(dataclasses.replace(report, step=2, stamp=38.0))
    assert update.status == BeliefStatus.REJECTED and "is older than the last report's" in update.detail
    assert update.decision.outcome == Outcome.ABORTED and "clock went back 12.0 s" in update.decision.detail
    assert tracker.sessions["t"].node is before
    step0 = SimulatedTarget(intruder, "t", intruder.horizon).reset(1, seed=2, true_model=0)
    assert tracker.observe(dataclasses.replace(step0, stamp=10.0)).status == BeliefStatus.OK


def test_resume_does_not_count_the_time_inactive_as_silence(intruder):
    now = [0.0]
    tracker = Tracker(intruder, lambda target_id: make_planner(PlannerSettings("exact"), intruder), session_timeout=5.0,
                      clock=lambda: now[0])
    tracker.observe(SimulatedTarget(intruder, "t", intruder.horizon).reset(0, seed=5, true_model=0))
    now[0] = 60.0  # inactive for a minute
    tracker.resume()
    assert tracker.expire() == []
    now[0] = 65.5
    assert [d.outcome for d in tracker.expire()] == [Outcome.ABORTED]
