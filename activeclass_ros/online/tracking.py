"""Per-target belief tracking and receding-horizon planning, in plain Python (no ROS).

The classifier node is a thin adapter over :class:`Tracker`; the offline replay tool feeds it
the same :class:`~activeclass_ros.online.reports.TargetReport` values read from a recording, with
each target's planner built from the same
:class:`~activeclass_ros.core.solvers.PlannerSettings`.
For every target id the tracker keeps one :class:`TargetSession`: the simulator run and
episode it follows, the belief node ``(s, b, e, k)`` of that episode, its planner and, once the
episode is over, its :class:`Decision`.

The protocol (``docs/ros.md``, "Protocol"), per target:

* a step-0 report starts an episode: of a new run (a restarted simulator; an open episode of
  the old run ends ``ABORTED``), or of the same run with a larger episode number (an open
  episode ends ``ABORTED``, superseded).  A step 0 of an episode already started or decided, or
  of an older one, is *stale*: rejected, a decided episode never reopens;
* a step-``k+1`` report of the open episode advances its belief by eq. (2);
* a repeat of the current step with the same content is a re-sent report (the simulator heard
  no action): rejected, and :attr:`Update.resend` asks the node to send the last action again;
* a step > 0 of an episode this tracker never saw start (the classifier restarted, or its
  step 0 was lost) cannot be tracked -- the belief depends on the whole history -- so that
  episode ends ``ABORTED`` at once, and the simulator moves on;
* an open episode with no accepted report for ``session_timeout`` seconds ends ``ABORTED``
  (:meth:`Tracker.expire`);
* when the clock of the stamps jumps -- back, forward by more than ``session_timeout``, or to
  another time source (``use_sim_time``) -- every open episode ends ``ABORTED`` ("clock jumped
  back 12.3 s") and the stamp check starts afresh (:meth:`Tracker.clock_jumped`);
* a report of an episode already decided gets that decision again, whatever its step (the
  simulator missed it), counted as a duplicate like a re-sent report.

A report is otherwise *rejected* -- the session keeps its last good belief -- when it does not
decode against the model (see :class:`~activeclass_ros.online.reports.ReportDecoder`), names a
target not allowed, skips or repeats a step, belongs to another episode of the run, or is
impossible under every model with positive belief (eq. (2)).  A report of the open episode
stamped before the last one is rejected and ends the episode ``ABORTED`` ("the sender's clock
went back"): every later report of its sender would be older too.  A report after the episode's decision changes nothing either; it gets the
status ``terminal``.

The episode ends when its node is terminal by the one outcome rule
(:mod:`~activeclass_ros.core.outcome`: ``UNSAFE``, ``CLASSIFIED``, ``HORIZON_REACHED``,
``COST_EXHAUSTED``); a report the simulator marks ``terminal`` (the world stopped) at an open
node ends it ``ABORTED``: the world stopped before the belief could end it.

Memory is bounded: at most ``max_targets`` sessions, of which the open ones and the
:data:`IDLE_PLANNERS` most recently heard decided ones hold a planner; a new target evicts the
least recently heard *decided* session, whose decision is remembered in a table of at most
:data:`ENDED_MEMORY` entries (so a stale report of it is still recognised), and is refused when
every session is open.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from dataclasses import dataclass
from enum import Enum
from typing import Callable


from ..core.planner import Planner, PlanResult
from ..core.outcome import Outcome
from ..core.problem import ClassificationProblem, ImpossibleObservation, Node
from .reports import Decoded, InvalidReport, ReportDecoder, TargetReport

#: Default ``max_targets``: targets tracked at once, each with its own planner.
DEFAULT_MAX_TARGETS = 100
#: Decisions of evicted sessions remembered (to reject their stale reports).
ENDED_MEMORY = 1000
#: Decided sessions that keep their planner for their target's next episode (the most recently
#: heard); the others drop it and build a new one when their target comes back (a planner holds
#: its belief graph: about 1.4 MB for the intruder).
IDLE_PLANNERS = 16


class BeliefStatus(str, Enum):
    """What the last report did to a belief (the ``STATUS_*`` constants of ``Belief``)."""

    OK = "ok"
    REJECTED = "rejected"
    TERMINAL = "terminal"


@dataclass(frozen=True)
class Decision:
    """The end of one episode of one target: the claimed value (empty unless classified).

    ``detail`` says why in words when the outcome alone does not (``ABORTED``).
    """

    target_id: str
    episode: int
    attribute: str
    value: str
    confidence: float  # belief mass of the best value
    steps: int
    cost: float
    outcome: Outcome
    run_id: str = ""
    detail: str = ""


@dataclass(frozen=True)
class BeliefSnapshot:
    """A target's belief and task context, as published on the belief topic."""

    target_id: str
    episode: int
    step: int
    model_names: tuple[str, ...]
    probabilities: tuple[float, ...]
    attribute: str
    values: tuple[str, ...]  # the values that have a threshold
    marginals: tuple[float, ...]
    thresholds: tuple[float, ...]
    cost: float
    cost_bound: float
    horizon: int
    status: BeliefStatus
    detail: str = ""


@dataclass(frozen=True)
class Update:
    """What :meth:`Tracker.observe` did with one report.

    ``plan_next`` is true when the episode is open after an accepted report: call
    :meth:`Tracker.plan`.  ``decision`` is set on the report that ended the episode (or
    that belongs to an episode already decided, or to one this tracker cannot
    follow: ``ABORTED``).  ``superseded`` is the ``ABORTED`` decision of the open episode
    this report's new episode (or run) cut short.  ``resend`` is the last action of the
    current step, to publish again for a re-sent report.  ``duplicate`` is true for a report
    already answered (a re-sent one; its action or decision goes out again): not a rejection.
    ``mismatch`` says the report was impossible under every model and taken by re-synchronising
    (``mismatch_limit``).  ``belief`` is ``None`` only for a target the tracker holds no belief of.
    """

    target_id: str
    status: BeliefStatus
    detail: str
    belief: BeliefSnapshot | None
    decision: Decision | None = None
    plan_next: bool = False
    superseded: Decision | None = None
    resend: PlanResult | None = None
    mismatch: bool = False  # the report was impossible under every model and re-synchronised the state
    duplicate: bool = False


class Rejected(ValueError):
    """A report that must not change the belief (the message says why, in one line)."""


class PlanningError(RuntimeError):
    """The planner returned no action at an open node (a planner bug, not bad input)."""


class TargetSession:
    """One target: the run and episode it follows, the belief node, its planner and decision."""

    def __init__(self, target_id: str, problem: ClassificationProblem, make_planner: Callable[[], Planner]):
        self.target_id = target_id
        self.problem = problem
        self.make_planner = make_planner
        self.planner: Planner | None = None  # built at the first start, dropped when idle
        self.run_id: str | None = None
        self.episode: int | None = None
        self.node: Node | None = None
        self.decision: Decision | None = None
        self.last_report: Decoded | None = None  # of the current step, to recognise a re-sent one
        self.last_plan: PlanResult | None = None  # the answer at the current step
        self.stamp = 0.0  # header stamp of the last accepted report of this episode
        self.heard = 0.0  # tracker clock at the last accepted report
        self.mismatches = 0  # reports of this episode impossible under every model (re-synchronised)
        self.mismatch = ""  # why the last report was one of them; empty when it was not

    @property
    def is_open(self) -> bool:
        return self.node is not None and self.decision is None

    def start(self, run_id: str, episode: int, decoded: Decoded) -> None:
        """A new episode from the prior belief at the step-0 state."""
        if self.planner is None:
            self.planner = self.make_planner()
        else:
            self.planner.reset()
        self.run_id, self.episode = run_id, episode
        self.node = Node(decoded.state, self.problem.priors.copy(), 0.0, 0)
        self.decision, self.last_report, self.last_plan = None, decoded, None
        self.mismatches, self.mismatch = 0, ""

    def advance(self, step: int, decoded: Decoded, resynchronise: bool = False) -> None:
        """Apply the observed transition of step ``step`` (eq. (2)); raises :class:`Rejected`.

        A transition impossible under every model is rejected, or with ``resynchronise`` taken by
        :meth:`~activeclass_ros.core.problem.ClassificationProblem.resynchronised` (the state moves to
        the observed one, the belief is kept) and counted in :attr:`mismatches`."""
        expected = self.node.step + 1
        if step != expected:
            word = "repeats" if step < expected else "skips (a report was lost or forged)"
            raise Rejected(f"target {self.target_id!r}: step {step} {word} (expected step {expected})")
        self.mismatch = ""
        try:
            self.node = self.problem.observe(self.node, decoded.action, decoded.state, decoded.observation)
        except ImpossibleObservation as err:
            if not resynchronise:
                raise Rejected(f"target {self.target_id!r}: impossible observation: {err}") from None
            self.node = self.problem.resynchronised(self.node, decoded.action, decoded.state)
            self.mismatches += 1
            self.mismatch = (f"target {self.target_id!r} step {step}: model mismatch {self.mismatches}: {err}; "
                             "re-synchronised to the observed state, belief kept")
        self.last_report, self.last_plan = decoded, None

    def finish(self, outcome: Outcome, detail: str = "") -> Decision:
        """Record the end of the episode."""
        value, mass = self.problem.decision(self.node.belief)
        self.decision = Decision(self.target_id, self.episode, self.problem.task.attribute,
                                 value if outcome == Outcome.CLASSIFIED else "", mass,
                                 self.node.step, self.node.cost, outcome, self.run_id or "", detail)
        return self.decision

    def plan(self, deadline: float | None) -> PlanResult:
        """The planner's answer at the current node (receding horizon)."""
        result = self.planner.plan(self.node, deadline)
        if result.action is None:
            raise PlanningError(f"target {self.target_id!r}: planner {self.planner.name!r} returned no action "
                                f"at an open node ({result.reason or 'no reason given'})")
        self.last_plan = result
        return result

    def snapshot(self, status: BeliefStatus, detail: str = "") -> BeliefSnapshot:
        problem = self.problem
        mass = problem.goal_mass(self.node.belief)[0]
        return BeliefSnapshot(
            target_id=self.target_id, episode=self.episode, step=self.node.step,
            model_names=tuple(problem.model_names), probabilities=tuple(map(float, self.node.belief)),
            attribute=problem.task.attribute, values=tuple(problem.goal_values),
            marginals=tuple(map(float, mass)), thresholds=tuple(map(float, problem.goal_thresholds)),
            cost=float(self.node.cost), cost_bound=float(problem.cost_bound), horizon=int(problem.horizon),
            status=status, detail=detail)


def _stale(last: Decision | None, run_id: str, episode: int, step: int) -> str:
    """Why a report of ``(run_id, episode)`` is stale after ``last`` (empty: it is not)."""
    if last is None or last.run_id != run_id or episode > last.episode:
        return ""
    if episode < last.episode:
        return f"episode {episode} is older than episode {last.episode} of this run"
    return "" if step > 0 else f"episode {episode} was decided ({last.outcome.name}); it never reopens"


class Tracker:
    """All targets of one classifier: routes each report to its :class:`TargetSession`.

    ``make_planner(target_id)`` builds the planner of a new target.  With ``expected_targets``
    only those ids are accepted; otherwise any id announced by a step-0 report is, up to
    ``max_targets`` at once.  ``session_timeout`` (seconds of ``clock``; ``None``: never) is
    the silence after which :meth:`expire` aborts an open episode.  With ``mismatch_limit`` (position
    mode, ``docs/field.md``) a report impossible under every model re-synchronises the state instead
    of being rejected, and the ``mismatch_limit``-th such report of an episode ends it
    ``MODEL_MISMATCH``; ``None`` (report mode): such a report is rejected.
    """

    def __init__(self, problem: ClassificationProblem, make_planner: Callable[[str], Planner],
                 expected_targets: tuple[str, ...] = (), max_targets: int = DEFAULT_MAX_TARGETS,
                 session_timeout: float | None = None, clock: Callable[[], float] = time.monotonic,
                 mismatch_limit: int | None = None):
        if mismatch_limit is not None and mismatch_limit < 1:
            raise ValueError(f"mismatch_limit must be at least 1, got {mismatch_limit}")
        if max_targets < 1:
            raise ValueError(f"max_targets must be at least 1, got {max_targets}")
        self.problem = problem
        self.decoder = ReportDecoder(problem)
        self.make_planner = make_planner
        self.expected_targets = frozenset(expected_targets)
        self.max_targets = max_targets
        self.session_timeout = session_timeout
        self.clock = clock
        self.mismatch_limit = mismatch_limit
        self.sessions: OrderedDict[str, TargetSession] = OrderedDict()  # least recently heard first
        self.ended: OrderedDict[str, Decision] = OrderedDict()  # last decision of an evicted session

    def observe(self, report: TargetReport) -> Update:
        """Validate ``report`` and update its target's belief; never raises on bad input."""
        update = self._observe(report)
        if update.decision is not None or update.superseded is not None:
            self._release_idle_planners()
        return update

    def _observe(self, report: TargetReport) -> Update:
        session = self.sessions.get(report.target_id)
        try:
            decoded = self.decoder.decode(report)
            if (session is not None and session.is_open and report.stamp < session.stamp
                    and (session.run_id, session.episode) == (report.run_id, report.episode)):
                return self._stamp_went_back(session, report)
            if (session is not None and session.is_open and (session.run_id, session.episode, session.node.step)
                    == (report.run_id, report.episode, report.step)):
                return self._repeat(session, report, decoded)
            if report.step == 0:
                session, superseded = self._start(session, report, decoded)
            else:
                update = self._follow(session, report, decoded)
                if update is not None:
                    return update
                superseded = None
        except (InvalidReport, Rejected) as err:
            session = self.sessions.get(report.target_id)
            belief = None if session is None or session.node is None else session.snapshot(BeliefStatus.REJECTED, str(err))
            return Update(report.target_id, BeliefStatus.REJECTED, str(err), belief)
        session.stamp, session.heard = report.stamp, self.clock()
        self.sessions.move_to_end(report.target_id)
        outcome, detail = self.problem.outcome(session.node), ""
        if outcome == Outcome.OPEN and report.terminal:
            outcome = Outcome.ABORTED
            why = "entered an unsafe state" if report.terminated else "truncated it at its step limit"
            detail = (f"the world ended the episode at step {session.node.step} ({why}), before the belief did "
                      f"(H={self.problem.horizon})")
        mismatch = session.mismatch if report.step > 0 else ""
        if outcome == Outcome.OPEN and mismatch and session.mismatches >= self.mismatch_limit:
            outcome = Outcome.MODEL_MISMATCH
            detail = (f"{session.mismatches} steps impossible under every model (mismatch_limit "
                      f"{self.mismatch_limit}); the last: {mismatch}")
        if outcome == Outcome.OPEN:
            return Update(report.target_id, BeliefStatus.OK, mismatch, session.snapshot(BeliefStatus.OK, mismatch),
                          plan_next=True, superseded=superseded, mismatch=bool(mismatch))
        decision = session.finish(outcome, detail)
        return Update(report.target_id, BeliefStatus.TERMINAL, detail or outcome.name,
                      session.snapshot(BeliefStatus.TERMINAL, outcome.name), decision, superseded=superseded,
                      mismatch=bool(mismatch))

    def _start(self, session: TargetSession | None, report: TargetReport,
               decoded: Decoded) -> tuple[TargetSession, Decision | None]:
        """Start the episode of a step-0 report; the session and the open episode it cut short."""
        last = self.ended.get(report.target_id) if session is None else session.decision
        if session is not None and session.is_open and session.run_id == report.run_id:
            if report.episode == session.episode:
                raise Rejected(f"target {report.target_id!r}: episode {report.episode} already started "
                               "(step 0 repeated)")
            if report.episode < session.episode:
                raise Rejected(f"target {report.target_id!r}: stale step 0: episode {report.episode} is older "
                               f"than the open episode {session.episode}")
        why = _stale(last, report.run_id, report.episode, 0)
        if why:
            raise Rejected(f"target {report.target_id!r}: stale step 0: {why}")
        superseded = None
        if session is None:
            session = self._new_session(report.target_id)
        elif session.is_open:
            cause = (f"episode {report.episode} started before it ended" if session.run_id == report.run_id
                     else f"the simulator restarted (run {session.run_id!r}, now run {report.run_id!r})")
            superseded = session.finish(Outcome.ABORTED, cause)
        session.start(report.run_id, report.episode, decoded)
        return session, superseded

    def _follow(self, session: TargetSession | None, report: TargetReport, decoded: Decoded) -> Update | None:
        """A step > 0: ``None`` after advancing the open episode, else the answer (raises :class:`Rejected`)."""
        target_id = report.target_id
        last = self.ended.get(target_id) if session is None else session.decision
        why = _stale(last, report.run_id, report.episode, report.step)
        if why:
            raise Rejected(f"target {target_id!r}: stale report: {why}")
        if last is not None and (last.run_id, last.episode) == (report.run_id, report.episode):
            # the simulator did not get the decision (lost, or published while it could not hear)
            belief = (None if session is None or session.node is None
                      else session.snapshot(BeliefStatus.TERMINAL, "episode already decided"))
            return Update(target_id, BeliefStatus.TERMINAL, "episode already decided", belief, last, duplicate=True)
        if session is not None and session.is_open:
            if session.run_id != report.run_id:
                raise Rejected(f"target {target_id!r}: a report of run {report.run_id!r} while episode "
                               f"{session.episode} of run {session.run_id!r} is open (stale, or its step 0 was lost)")
            if report.episode != session.episode:
                raise Rejected(f"target {target_id!r}: episode {report.episode} is not the current episode "
                               f"{session.episode}")
            session.advance(report.step, decoded, resynchronise=self.mismatch_limit is not None)
            return None
        return self._lost(session, report)

    def _stamp_went_back(self, session: TargetSession, report: TargetReport) -> Update:
        """A report of the open episode stamped before the last one: its sender's clock went back (one
        publisher's reports arrive in order), so every later report would be older too -- the episode
        ends ``ABORTED`` now instead of rejecting them until ``session_timeout``."""
        detail = (f"target {report.target_id!r}: stamp {report.stamp:.6f} is older than the last report's "
                  f"({session.stamp:.6f}): the sender's clock went back {session.stamp - report.stamp:.1f} s")
        decision = session.finish(Outcome.ABORTED, detail)
        return Update(report.target_id, BeliefStatus.REJECTED, detail, session.snapshot(BeliefStatus.REJECTED, detail),
                      decision)

    def _repeat(self, session: TargetSession, report: TargetReport, decoded: Decoded) -> Update:
        """The current step again: a re-sent report gets the last action again."""
        if decoded != session.last_report:
            raise Rejected(f"target {report.target_id!r}: step {report.step} repeated with other content")
        session.heard = self.clock()
        detail = f"target {report.target_id!r}: step {report.step} repeated (re-sent report)"
        return Update(report.target_id, BeliefStatus.REJECTED, detail, session.snapshot(BeliefStatus.REJECTED, detail),
                      resend=session.last_plan, duplicate=True)

    def _lost(self, session: TargetSession | None, report: TargetReport) -> Update:
        """A step > 0 of an episode this tracker never saw start (and no episode open): it ends ``ABORTED`` now."""
        target_id = report.target_id
        if session is None:
            self._check_allowed(target_id)
        detail = (f"target {target_id!r}: no belief for episode {report.episode} of run {report.run_id!r}: "
                  "its step 0 never arrived here (the classifier restarted?)")
        decision = Decision(target_id, report.episode, self.problem.task.attribute, "", 0.0, report.step, 0.0,
                            Outcome.ABORTED, report.run_id, detail)
        if session is None:
            self._remember(decision)
        else:
            session.run_id, session.episode, session.node, session.decision = (report.run_id, report.episode,
                                                                               None, decision)
        return Update(target_id, BeliefStatus.REJECTED, detail, None, decision)

    def expire(self) -> list[Decision]:
        """End (``ABORTED``) every open episode silent for ``session_timeout``; their decisions."""
        if self.session_timeout is None:
            return []
        now, out = self.clock(), []
        for session in self.sessions.values():
            if session.is_open and now - session.heard > self.session_timeout:
                out.append(session.finish(Outcome.ABORTED, f"no report for {self.session_timeout:g} s "
                                                           "(the simulator stopped?)"))
        self._release_idle_planners()
        return out

    def clock_jumped(self, seconds: float, new_source: str = "") -> list[Decision]:
        """The clock of the stamps jumped by ``seconds`` (or, ``new_source`` given, now runs on that
        time source: ``use_sim_time`` flipped).  A jump back, to another source, or forward by more
        than ``session_timeout`` ends every open episode ``ABORTED`` with what happened as its detail
        and starts the stamp check afresh for every target; their decisions.  A smaller forward jump
        changes nothing (``[]``)."""
        if new_source:
            detail = f"the clock changed to {new_source}"
        elif seconds < 0:
            detail = f"clock jumped back {-seconds:.1f} s"
        elif self.session_timeout is not None and seconds > self.session_timeout:
            detail = f"clock jumped forward {seconds:.1f} s (more than session_timeout {self.session_timeout:g} s)"
        else:
            return []
        out = [session.finish(Outcome.ABORTED, detail) for session in self.sessions.values() if session.is_open]
        for session in self.sessions.values():
            session.stamp = 0.0
        self._release_idle_planners()
        return out

    def resume(self) -> None:
        """The classifier is active again: the time it was inactive does not count as silence, so
        no open episode expires for it (every open session is heard now)."""
        now = self.clock()
        for session in self.sessions.values():
            if session.is_open:
                session.heard = now

    def _release_idle_planners(self) -> None:
        """Keep the planners of the :data:`IDLE_PLANNERS` most recently heard decided sessions only."""
        idle = [s for s in reversed(self.sessions.values()) if not s.is_open and s.planner is not None]
        for session in idle[IDLE_PLANNERS:]:
            session.planner = None

    def retune(self, problem: ClassificationProblem) -> None:
        """Plan with new settings from the next decision on (the classifier's live parameters):
        every session takes ``problem`` (the same models, perhaps other thresholds) and an open one a
        new planner from ``make_planner`` now, a decided one at its next episode."""
        self.problem = problem
        self.decoder = ReportDecoder(problem)
        for session in self.sessions.values():
            session.problem = problem
            session.planner = session.make_planner() if session.is_open else None

    def plan(self, target_id: str, deadline: float | None = None) -> PlanResult:
        """Plan the next action of an open target (after an update with ``plan_next``)."""
        return self.sessions[target_id].plan(deadline)

    def _check_allowed(self, target_id: str) -> None:
        if self.expected_targets and target_id not in self.expected_targets:
            raise Rejected(f"unknown target {target_id!r}: not one of the expected targets "
                           f"({', '.join(sorted(self.expected_targets))})")

    def _remember(self, decision: Decision) -> None:
        self.ended[decision.target_id] = decision
        self.ended.move_to_end(decision.target_id)
        while len(self.ended) > ENDED_MEMORY:
            self.ended.popitem(last=False)

    def _new_session(self, target_id: str) -> TargetSession:
        """A session for a new target, evicting the least recently heard decided one when full."""
        self._check_allowed(target_id)
        if len(self.sessions) >= self.max_targets:
            evicted = next((s for s in self.sessions.values() if not s.is_open), None)
            if evicted is None:
                raise Rejected(f"target {target_id!r} refused: max_targets ({self.max_targets}) targets are open")
            del self.sessions[evicted.target_id]
            if evicted.decision is not None:
                self._remember(evicted.decision)
        session = TargetSession(target_id, self.problem, lambda: self.make_planner(target_id))
        self.sessions[target_id] = session
        self.ended.pop(target_id, None)
        return session
