"""The classifier's planning loop, without ROS: every report answered within its deadline, for all targets.

The classifier node (:mod:`activeclass_ros.nodes.classifier_node`) is an adapter over
:class:`PlanningLoop`: its subscription callback stamps each report with its arrival (the
middleware's reception time, :func:`arrival_of`) and hands it to :meth:`PlanningLoop.submit`;
everything else happens on the loop's one planning thread:

* the inbox is bounded (:data:`INBOX_PER_TARGET` reports per tracked target); what overflows is
  dropped oldest first, counted and logged (the simulator re-sends what goes unanswered);
* each report updates its target's belief (eq. (2)) through the
  :class:`~activeclass_ros.online.tracking.Tracker`; a report that needs no plan (rejected,
  re-sent, terminal) is answered at once;
* the open targets are planned earliest deadline first, each within its share of the time left
  (:class:`~activeclass_ros.online.deadlines.PlanQueue`); the deadline is ``time_limit``
  seconds from the report's *arrival*, less :data:`PUBLISH_MARGIN` for the update and publishing;
* every :data:`EXPIRE_PERIOD` seconds the sessions silent for ``session_timeout`` end ``ABORTED``;
* a clock jump (:meth:`PlanningLoop.clock_jumped`, in order with the reports around it) ends the
  open episodes as :meth:`~activeclass_ros.online.tracking.Tracker.clock_jumped` says;
* :meth:`PlanningLoop.pause` (the node is deactivated) waits for the step in progress and holds
  the thread, so nothing is published while the node cannot publish and no session expires;
  :meth:`PlanningLoop.resume` goes on where it stopped, the time paused not counted as silence;
* a re-sent report (one already answered) is counted as a duplicate, not a rejection;
* a retune (new planner settings or thresholds, :meth:`PlanningLoop.retune`) applies between
  two decisions;
* latencies (arrival -> action), simulations and counts go to :class:`PlanningStats`;
* in position mode (``positions``, :mod:`~activeclass_ros.online.positions`) each arrival is a
  tracker's position: the :class:`~activeclass_ros.online.positions.PositionFeed` checks it and
  makes it the target's next step (or rejects it), the tracker re-synchronises a step impossible
  under every model (counted as a mismatch) and answers the positions of a decided episode
  ``terminal`` (counted as ignored); each accepted step goes to :meth:`LoopOutput.position_step`.

What the loop produces goes to a :class:`LoopOutput` (the node publishes it as messages); the
loop itself never touches ROS, so it runs and is tested in plain Python.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Generic, Protocol, TypeVar

from ..core.planner import PlanResult
from ..core.problem import ClassificationProblem
from ..core.solvers import PlannerSettings, load_kernels, make_planner
from .deadlines import PlanQueue
from .positions import PositionFeed, PositionInput, PositionRejected, PositionReport
from .reports import TargetReport
from .shards import Shard
from .tracking import DEFAULT_MAX_TARGETS, BeliefStatus, Decision, Tracker, Update

#: Seconds before the deadline that planning stops, for the belief update and publishing.
PUBLISH_MARGIN = 0.005
#: Seconds between two looks for silent open episodes (``session_timeout``).
EXPIRE_PERIOD = 0.5
#: Decisions over which the statistics give the latency p95 and the simulations per decision.
STATS_WINDOW = 1000
#: Reports queued per tracked target before the oldest are dropped (counted, logged; the
#: simulator re-sends what goes unanswered).
INBOX_PER_TARGET = 20

Message = TypeVar("Message")


@dataclass
class Arrival(Generic[Message]):
    """One report as it arrived: what it says, its reception time (``perf_counter``, and ns since
    the epoch) and the message it came in (kept for the output, e.g. to log it)."""

    report: TargetReport | PositionReport
    perf: float
    received_ns: int
    msg: Message | None = None
    #: Position mode: the position this arrival was (``report`` is then the step it made).
    position: PositionReport | None = None


def arrival_of(report: TargetReport | PositionReport, msg: Message, info: Any) -> Arrival[Message]:
    """When ``msg`` (carrying ``report``) arrived: the middleware's reception stamp
    (``info["received_timestamp"]``, ns), mapped onto ``perf_counter``; now when the middleware
    gives none (or one from the future)."""
    perf, now_ns = time.perf_counter(), time.time_ns()
    received = info.get("received_timestamp") or 0 if isinstance(info, dict) else 0
    waited = (now_ns - received) * 1e-9 if 0 < received <= now_ns else 0.0
    return Arrival(report, perf - min(waited, 60.0), received if waited else now_ns, msg)


@dataclass(frozen=True)
class ClockJump:
    """The node's clock jumped by ``seconds`` (``new_source``: it now runs on that time source)."""

    seconds: float
    new_source: str = ""


@dataclass
class PendingPlan:
    """An open target waiting for its action: its report and the update of its report."""

    arrival: Arrival
    update: Update


@dataclass
class PlanningStats:
    """What the loop counts since it was built (read with :meth:`PlanningLoop.stats_copy`)."""

    open_targets: int = 0
    decisions: int = 0  # actions planned and published
    decided: int = 0  # episodes ended (decision messages)
    rejected: int = 0  # reports rejected
    duplicates: int = 0  # reports already answered, answered again (re-sent by the simulator)
    dropped: int = 0  # reports dropped: inbox overflow, and what the middleware says it lost
    other_shard: int = 0  # reports of targets another shard plans (left to it)
    deadline_misses: int = 0  # actions published after their deadline
    failures: int = 0  # plans that raised
    mismatches: int = 0  # position mode: steps impossible under every model (re-synchronised)
    ignored: int = 0  # position mode: positions of an episode already decided
    latencies: deque = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))  # arrival -> action, s
    simulations: deque = field(default_factory=lambda: deque(maxlen=STATS_WINDOW))

    def copy(self) -> PlanningStats:
        return replace(self, latencies=deque(self.latencies, STATS_WINDOW),
                       simulations=deque(self.simulations, STATS_WINDOW))


class LoopOutput(Protocol):
    """Where the loop's answers go (the classifier node publishes them; a test records them).

    Called from the planning thread only.  The message-building methods return what they
    published, so that :meth:`answered` can log the whole answer of one report.
    """

    def action(self, update: Update, run_id: str, result: PlanResult) -> Any:
        """Publish the planned action of ``update``'s target."""

    def belief(self, arrival: Arrival, update: Update) -> Any:
        """Publish the belief after a report (or, ``update.belief`` being ``None``, its rejection)."""

    def decision(self, decision: Decision) -> Any:
        """Publish the end of an episode."""

    def answered(self, arrival: Arrival, published: list) -> None:
        """Everything published for one report, after publishing (e.g. to log it to rerun)."""

    def log(self, level: str, text: str, throttle: float = 0.0) -> None:
        """Log ``text`` at ``level`` (``info``, ``warning``, ``error``); a warning with ``throttle`` at most
        once per ``throttle`` seconds."""

    def position_step(self, arrival: Arrival) -> Any:
        """Position mode only: publish the step that the position ``arrival.position`` made
        (``arrival.report``), before its answer."""


class PlanningLoop:
    """The classifier's scheduler: inbox, belief updates, earliest-deadline planning, expiry, retuning.

    ``settings`` describes every target's planner (each with its own seed,
    :meth:`~activeclass_ros.core.solvers.PlannerSettings.for_target`); its ``time_limit`` is the
    per-report deadline.  ``target_ids``, ``max_targets`` and ``session_timeout`` go to the
    :class:`~activeclass_ros.online.tracking.Tracker`; ``shard`` is this loop's share of the
    targets (:mod:`~activeclass_ros.online.shards`): the reports of other targets are counted
    and left to their shard.  :meth:`start` runs the planning thread, :meth:`stop` ends it;
    :meth:`submit`, :meth:`clock_jumped`, :meth:`pause`, :meth:`resume`, :meth:`clear`,
    :meth:`retune`, :meth:`count_dropped` and :meth:`stats_copy` may be called from any thread.
    With ``positions`` the loop takes positions
    (:class:`~activeclass_ros.online.positions.PositionReport` arrivals) instead of reports.
    """

    def __init__(self, problem: ClassificationProblem, settings: PlannerSettings, output: LoopOutput, *,
                 target_ids: tuple[str, ...] = (), max_targets: int = DEFAULT_MAX_TARGETS,
                 session_timeout: float | None = None, shard: Shard = Shard(),
                 positions: PositionInput | None = None):
        self.problem, self.settings, self.output, self.shard = problem, settings, output, shard
        self.tracker = Tracker(problem, self._planner_of, target_ids, max_targets, session_timeout,
                               mismatch_limit=None if positions is None else positions.mismatch_limit)
        self.feed = None if positions is None else PositionFeed(problem, positions.georeference, positions.map_frame,
                                                                session_timeout, self.tracker.clock)
        self.inbox_limit = INBOX_PER_TARGET * max_targets
        self._wakeup = threading.Condition()
        self._inbox: deque[Arrival | ClockJump] = deque()
        self._retuned: tuple[PlannerSettings, ClassificationProblem] | None = None
        self._stopping = False
        self._paused = False
        self._busy = False  # the planning thread is in a step (it may publish)
        self._thread: threading.Thread | None = None
        self._stats_lock = threading.Lock()
        self.stats = PlanningStats()

    @property
    def deadline(self) -> float | None:
        """Seconds from a report's arrival to its action (``None``: none)."""
        return self.settings.time_limit

    def _planner_of(self, target_id: str):
        return make_planner(self.settings.for_target(target_id), self.problem)

    # ------------------------------------------------------------------ any thread
    def warm_up(self) -> float:
        """Load the planner's kernels (:func:`~activeclass_ros.core.solvers.load_kernels`), so
        compilation and caches do not delay the first target; its seconds."""
        return load_kernels(self.settings, self.problem)

    def start(self) -> None:
        """Run the planning thread."""
        self._stopping = False
        self._thread = threading.Thread(target=self.run, name="classifier-planning", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        """End the planning thread (after the decision in progress)."""
        with self._wakeup:
            self._stopping = True
            self._wakeup.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=timeout)
            self._thread = None

    def submit(self, arrival: Arrival) -> None:
        """Queue one report; the oldest are dropped (counted) when the inbox is full.  A report of
        another shard's target is counted and left to that shard."""
        if not self.shard.owns(arrival.report.target_id):
            with self._stats_lock:
                self.stats.other_shard += 1
            return
        with self._wakeup:
            self._inbox.append(arrival)
            overflow = len(self._inbox) - self.inbox_limit
            for _ in range(max(0, overflow)):
                self._drop_oldest_arrival()
            self._wakeup.notify_all()
        if overflow > 0:
            self.count_dropped(overflow, "the planning queue is full")

    def _drop_oldest_arrival(self) -> None:
        for k, item in enumerate(self._inbox):
            if isinstance(item, Arrival):
                del self._inbox[k]
                return

    def clock_jumped(self, seconds: float, new_source: str = "") -> None:
        """The clock of the reports' stamps jumped by ``seconds`` (or, ``new_source`` given, changed to
        that time source): handled after the reports queued before it, before those after it."""
        with self._wakeup:
            self._inbox.append(ClockJump(seconds, new_source))
            self._wakeup.notify_all()

    def pause(self, timeout: float = 30.0) -> None:
        """Hold the planning thread after the step in progress (which may still publish): until
        :meth:`resume`, nothing is planned, published or expired; reports and clock jumps queue."""
        with self._wakeup:
            self._paused = True
            self._wakeup.notify_all()
            self._wakeup.wait_for(lambda: not self._busy, timeout)

    def resume(self) -> None:
        """Go on after :meth:`pause`; the time paused does not count towards ``session_timeout``."""
        with self._wakeup:
            self._paused = False
            if not self._busy:  # the thread is held: the tracker is this caller's
                self.tracker.resume()
            self._wakeup.notify_all()

    def clear(self) -> None:
        """Drop the reports not yet taken (the node was deactivated; the simulator re-sends them),
        counted as dropped; queued clock jumps stay."""
        with self._wakeup:
            kept = [item for item in self._inbox if isinstance(item, ClockJump)]
            cleared = len(self._inbox) - len(kept)
            self._inbox = deque(kept)
        if cleared:
            self.count_dropped(cleared, "queued when the classifier was deactivated")

    def count_dropped(self, count: int, why: str) -> None:
        """``count`` reports were lost before the loop saw them (``why``): counted and logged."""
        with self._stats_lock:
            self.stats.dropped += count
            dropped = self.stats.dropped
        self.output.log("warning", f"{count} observation(s) dropped ({why}); {dropped} in all; the simulator "
                        "re-sends what goes unanswered", throttle=1.0)

    def retune(self, settings: PlannerSettings, problem: ClassificationProblem) -> None:
        """Plan with ``settings`` and ``problem`` (the same models, perhaps other thresholds) from the
        next decision on."""
        with self._wakeup:
            self._retuned = settings, problem
            self._wakeup.notify_all()

    def stats_copy(self) -> PlanningStats:
        with self._stats_lock:
            return self.stats.copy()

    # ------------------------------------------------------------------ planning thread
    def run(self) -> None:
        """The planning thread: take the queued reports, answer them, plan the open targets
        earliest deadline first, expire silent sessions; until :meth:`stop`."""
        pending: PlanQueue[PendingPlan] = PlanQueue()
        next_expiry = time.monotonic() + EXPIRE_PERIOD
        while True:
            with self._wakeup:
                self._busy = False
                self._wakeup.notify_all()  # a pause() waiting for the step to end
                while not self._stopping and (self._paused or (
                        not self._inbox and not pending and self._retuned is None
                        and time.monotonic() < next_expiry)):
                    self._wakeup.wait(timeout=None if self._paused else max(0.0, next_expiry - time.monotonic()))
                if self._stopping:
                    return
                self._busy = True
                items = list(self._inbox)
                self._inbox.clear()
                retuned, self._retuned = self._retuned, None
            if retuned is not None:
                self._safely(self._apply, *retuned)
            for item in items:  # one at a time: a failure loses no other report
                if isinstance(item, ClockJump):
                    self._safely(self._jumped, item, pending)
                else:
                    self._safely(self._receive, item, pending)
            if pending:
                self._safely(self._plan_one, pending)
            if time.monotonic() >= next_expiry:
                next_expiry = time.monotonic() + EXPIRE_PERIOD
                self._safely(self._expire, pending)
            open_targets = sum(session.is_open for session in self.tracker.sessions.values())
            with self._stats_lock:
                self.stats.open_targets = open_targets

    def _safely(self, step, *args) -> None:
        """Run one step of the loop; an exception is logged, never the end of the loop."""
        try:
            step(*args)
        except Exception as err:  # noqa: BLE001 - one bad message must not stop the classifier
            if not self._stopping:
                self.output.log("error", f"classifier step failed: {type(err).__name__}: {err}")

    def _expire(self, pending: PlanQueue[PendingPlan]) -> None:
        for decision in self.tracker.expire():
            pending.pop(decision.target_id)
            self._decide(decision)

    def _jumped(self, jump: ClockJump, pending: PlanQueue[PendingPlan]) -> None:
        decisions = self.tracker.clock_jumped(jump.seconds, jump.new_source)
        for decision in decisions:
            pending.pop(decision.target_id)
            self._decide(decision)
        if decisions:
            self.output.log("warning", f"{decisions[0].detail}: {len(decisions)} open episode(s) ended ABORTED, "
                            "stamp checks start afresh")
        elif jump.new_source or jump.seconds < 0:
            self.output.log("warning", f"clock {'changed to ' + jump.new_source if jump.new_source else 'jumped back'}"
                            f" ({jump.seconds:+.1f} s): no episode open, stamp checks start afresh")

    def _apply(self, settings: PlannerSettings, problem: ClassificationProblem) -> None:
        """Take a retune, unless its planner cannot be built for ``problem`` (refused, logged)."""
        try:
            make_planner(settings.for_target(""), problem)
        except ValueError as err:
            self.output.log("error", f"retune refused, still planning with {self.settings.planner}: {err}")
            return
        self.settings, self.problem = settings, problem
        self.tracker.retune(problem)
        if self.feed is not None:
            self.feed.retune(problem)
        thresholds = ", ".join(f"{v} >= {t:g}" for v, t in problem.task.thresholds.items())
        self.output.log("info", f"planning with {settings.planner}, {settings.samples} samples, deadline "
                        f"{settings.time_limit or 0:g} s, thresholds {thresholds}")

    def _receive(self, arrival: Arrival, pending: PlanQueue[PendingPlan]) -> None:
        """Update the belief of one report; answer it now unless its target is to be planned."""
        if isinstance(arrival.report, PositionReport) and not self._step_of(arrival):
            return
        report = arrival.report
        update = self.tracker.observe(report)
        if arrival.position is not None and self._count_position(arrival, update):
            # a position of a decided episode: ignored (counted), not a re-sent report whose
            # sender may have missed the decision
            update = replace(update, decision=None, duplicate=False)
        if update.superseded is not None:
            self._decide(update.superseded)
        if update.duplicate:
            with self._stats_lock:
                self.stats.duplicates += 1
        if update.resend is not None:
            self.output.action(update, report.run_id, update.resend)
            self.output.log("info", f"re-sent the action of target {report.target_id!r} step {report.step}")
        elif update.status == BeliefStatus.REJECTED and not update.duplicate:
            with self._stats_lock:
                self.stats.rejected += 1
            self.output.log("warning", f"rejected observation (target {report.target_id[:64]!r}, episode "
                            f"{report.episode}, step {report.step}): {update.detail}")
        moot = pending.pop(report.target_id) if update.status != BeliefStatus.REJECTED else None
        if moot is not None:  # a newer report of the target came first: answer the older one unplanned
            self._answer(moot.arrival, moot.update, None)
        if update.plan_next:
            deadline = None if self.deadline is None else arrival.perf + self.deadline - PUBLISH_MARGIN
            pending.push(report.target_id, PendingPlan(arrival, update), deadline)
        else:
            self._answer(arrival, update, None)

    def _step_of(self, arrival: Arrival) -> bool:
        """Position mode: make ``arrival``'s position its target's step report (true), or reject it
        and answer (false)."""
        position = arrival.position = arrival.report
        if self.feed is None:
            raise TypeError("a position arrived at a planning loop in report mode")
        try:
            arrival.report = self.feed.report(position, self.tracker)
            return True
        except PositionRejected as err:
            arrival.report = TargetReport(position.target_id, 0, 0, "", run_id=self.feed.run_id, stamp=position.stamp)
            session = self.tracker.sessions.get(position.target_id)
            belief = None if session is None or session.node is None else session.snapshot(BeliefStatus.REJECTED,
                                                                                            str(err))
            with self._stats_lock:
                self.stats.rejected += 1
            self.output.log("warning", f"rejected position: {err}")
            self._answer(arrival, Update(position.target_id, BeliefStatus.REJECTED, str(err), belief), None)
            return False

    def _count_position(self, arrival: Arrival, update: Update) -> bool:
        """Position mode: the feed takes an accepted (or ignored) step; mismatches and ignored positions
        are counted.  Whether the position was ignored (its episode was decided before it)."""
        if update.status == BeliefStatus.REJECTED:
            return False
        self.feed.taken(arrival.report)
        ignored = update.status == BeliefStatus.TERMINAL and (update.decision is None or update.duplicate)
        with self._stats_lock:
            self.stats.mismatches += update.mismatch
            self.stats.ignored += ignored
        if update.mismatch:
            self.output.log("warning", update.detail if update.status == BeliefStatus.OK else
                            f"target {update.target_id!r}: {update.detail}")
        if not ignored:
            self.output.position_step(arrival)
        return ignored

    def _plan_one(self, pending: PlanQueue[PendingPlan]) -> None:
        """Plan the target with the earliest deadline in its share of the time left."""
        target_id, first, deadline = pending.next(time.perf_counter())
        try:
            result = self.tracker.plan(target_id, deadline)
        except Exception as err:  # noqa: BLE001 - a failed plan must not stop the node or other targets
            with self._stats_lock:
                self.stats.failures += 1
            self.output.log("error", f"planning failed for target {target_id!r}: {err}")
            self._answer(first.arrival, first.update, None)
            return
        action = self.output.action(first.update, first.arrival.report.run_id, result)
        latency = time.perf_counter() - first.arrival.perf
        with self._stats_lock:
            stats = self.stats
            stats.decisions += 1
            stats.deadline_misses += self.deadline is not None and latency > self.deadline
            stats.latencies.append(latency)
            stats.simulations.append(result.simulations)
        self._answer(first.arrival, first.update, action)

    def _answer(self, arrival: Arrival, update: Update, action: Any | None) -> None:
        """The belief (after the action) and the decision of one report."""
        published = [] if action is None else [action]
        published.append(self.output.belief(arrival, update))
        if update.decision is not None:
            published.append(self._decide(update.decision, again=update.duplicate))
        self.output.answered(arrival, published)

    def _decide(self, d: Decision, again: bool = False) -> Any:
        """Publish ``d``; counted and logged unless sent ``again`` (for a duplicate report)."""
        msg = self.output.decision(d)
        if again:
            return msg
        with self._stats_lock:
            self.stats.decided += 1
        self.output.log("info", f"target {d.target_id!r} episode {d.episode}: {d.outcome.name}"
                        + (f" {d.value} ({d.confidence:.3f})" if d.value else "")
                        + f" after {d.steps} steps, cost {d.cost:g}" + (f": {d.detail}" if d.detail else ""))
        return msg
