"""Per-target belief tracking and receding-horizon planning, in plain Python (no ROS).

The classifier node is a thin adapter over :class:`Tracker`; the offline replay tool feeds it
the same :class:`~activeclass_ros.online.reports.TargetReport` values read from a recording, with
each target's planner built by the same :class:`PlannerSettings`.
For every target id the tracker keeps one :class:`TargetSession`: the belief node
``(s, b, e, k)`` of the current episode, its planner and, once the episode is over, its
:class:`Decision`.

An episode of a target starts with its step-0 report (any episode number but that of the
current, undecided episode) and then advances one step per report.  A report is *rejected* -- the session
keeps its last good belief -- when it does not decode against the model (see
:class:`~activeclass_ros.online.reports.ReportDecoder`), names a target never started, skips or
repeats a step, belongs to another episode, or is impossible under every model with
positive belief (eq. (2)).  A report after the episode's decision changes nothing either;
it gets the status ``terminal``.

The episode ends when its node is terminal by the one outcome rule
(:mod:`~activeclass_ros.core.outcome`: ``UNSAFE``, ``CLASSIFIED``, ``HORIZON_REACHED``,
``COST_EXHAUSTED``); a report the simulator marks ``terminal`` (the world stopped) also ends
it, as ``HORIZON_REACHED``.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from enum import Enum
from typing import Callable


from ..core.episode import EpisodeResult
from ..core.planner import Planner, PlanResult
from ..core.outcome import Outcome
from ..core.problem import ClassificationProblem, ImpossibleObservation, Node
from ..core.summary import summarise
from ..core.solvers import PLANNER_OPTIONS, make_planner
from .reports import InvalidReport, ReportDecoder, TargetReport


class BeliefStatus(str, Enum):
    """What the last report did to a belief (the ``STATUS_*`` constants of ``Belief``)."""

    OK = "ok"
    REJECTED = "rejected"
    TERMINAL = "terminal"


@dataclass(frozen=True)
class Decision:
    """The end of one episode of one target: the claimed value (empty unless classified)."""

    target_id: str
    episode: int
    attribute: str
    value: str
    confidence: float  # belief mass of the best value
    steps: int
    cost: float
    outcome: Outcome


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
    :meth:`Tracker.plan`.  ``decision`` is set on the report that ended the episode.
    ``belief`` is ``None`` only for a target the tracker has never seen.
    """

    target_id: str
    status: BeliefStatus
    detail: str
    belief: BeliefSnapshot | None
    decision: Decision | None = None
    plan_next: bool = False


class Rejected(ValueError):
    """A report that must not change the belief (the message says why, in one line)."""


class PlanningError(RuntimeError):
    """The planner returned no action at an open node (a planner bug, not bad input)."""


class TargetSession:
    """One target: the belief node of its current episode, its planner and its decision."""

    def __init__(self, target_id: str, problem: ClassificationProblem, planner: Planner):
        self.target_id = target_id
        self.problem = problem
        self.planner = planner
        self.episode: int | None = None
        self.node: Node | None = None
        self.decision: Decision | None = None

    def start(self, episode: int, state: int) -> None:
        """A new episode from the prior belief at ``state`` (the step-0 report).

        The number of a decided episode may come again: a restarted simulator counts anew.
        """
        if episode == self.episode and self.decision is None:
            raise Rejected(f"target {self.target_id!r}: episode {episode} already started (step 0 repeated)")
        self.planner.reset()
        self.episode = episode
        self.node = Node(state, self.problem.priors.copy(), 0.0, 0)
        self.decision = None

    def advance(self, episode: int, step: int, action: int, state: int, observation: int) -> None:
        """Apply the observed transition of step ``step`` (eq. (2)); raises :class:`Rejected`."""
        if episode != self.episode:
            raise Rejected(f"target {self.target_id!r}: episode {episode} is not the current episode {self.episode}")
        expected = self.node.step + 1
        if step != expected:
            word = "repeats" if step < expected else "skips"
            raise Rejected(f"target {self.target_id!r}: step {step} {word} (expected step {expected})")
        try:
            belief = self.problem.update_belief(self.node.state, self.node.belief, action, state, observation)
        except ImpossibleObservation as err:
            raise Rejected(f"target {self.target_id!r}: impossible observation: {err}") from None
        self.node = self.problem.step_node(self.node, action, state, observation, belief)

    def finish(self, outcome: Outcome) -> Decision:
        """Record the end of the episode."""
        value, mass = self.problem.decision(self.node.belief)
        self.decision = Decision(self.target_id, self.episode, self.problem.task.attribute,
                                 value if outcome == Outcome.CLASSIFIED else "", mass,
                                 self.node.step, self.node.cost, outcome)
        return self.decision

    def plan(self, deadline: float | None) -> PlanResult:
        """The planner's answer at the current node (receding horizon)."""
        result = self.planner.plan(self.node, deadline)
        if result.action is None:
            raise PlanningError(f"target {self.target_id!r}: planner {self.planner.name!r} returned no action "
                                f"at an open node ({result.reason or 'no reason given'})")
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


class Tracker:
    """All targets of one classifier: routes each report to its :class:`TargetSession`.

    ``make_planner(target_id)`` builds the planner of a new target.  With ``expected_targets``
    only those ids are accepted; otherwise any id announced by a step-0 report is.
    """

    def __init__(self, problem: ClassificationProblem, make_planner: Callable[[str], Planner],
                 expected_targets: tuple[str, ...] = ()):
        self.problem = problem
        self.decoder = ReportDecoder(problem)
        self.make_planner = make_planner
        self.expected_targets = frozenset(expected_targets)
        self.sessions: dict[str, TargetSession] = {}

    def observe(self, report: TargetReport) -> Update:
        """Validate ``report`` and update its target's belief; never raises on bad input."""
        session = self.sessions.get(report.target_id)
        try:
            decoded = self.decoder.decode(report)
            if (session is not None and session.decision is not None and report.episode == session.episode
                    and report.step > 0):
                return Update(report.target_id, BeliefStatus.TERMINAL, "episode already decided",
                              session.snapshot(BeliefStatus.TERMINAL, "episode already decided"))
            if report.step == 0:
                session = session or self._new_session(report.target_id)
                session.start(report.episode, decoded.state)
            elif session is None:
                raise Rejected(f"unknown target {report.target_id!r}: no step-0 report started it")
            else:
                session.advance(report.episode, report.step, decoded.action, decoded.state, decoded.observation)
        except (InvalidReport, Rejected) as err:
            belief = None if session is None or session.node is None else session.snapshot(BeliefStatus.REJECTED, str(err))
            return Update(report.target_id, BeliefStatus.REJECTED, str(err), belief)
        outcome = self.problem.outcome(session.node)
        if outcome == Outcome.OPEN and report.terminal:
            outcome = Outcome.HORIZON_REACHED
        if outcome == Outcome.OPEN:
            return Update(report.target_id, BeliefStatus.OK, "", session.snapshot(BeliefStatus.OK), plan_next=True)
        decision = session.finish(outcome)
        return Update(report.target_id, BeliefStatus.TERMINAL, outcome.name,
                      session.snapshot(BeliefStatus.TERMINAL, outcome.name), decision)

    def plan(self, target_id: str, deadline: float | None = None) -> PlanResult:
        """Plan the next action of an open target (after an update with ``plan_next``)."""
        return self.sessions[target_id].plan(deadline)

    def _new_session(self, target_id: str) -> TargetSession:
        if self.expected_targets and target_id not in self.expected_targets:
            raise Rejected(f"unknown target {target_id!r}: not one of the expected targets "
                           f"({', '.join(sorted(self.expected_targets))})")
        session = TargetSession(target_id, self.problem, self.make_planner(target_id))
        self.sessions[target_id] = session
        return session


# ---------------------------------------------------------------------------- planners
def planner_seed(seed: int, target_id: str) -> int:
    """A per-target seed, stable across runs (the planners of two targets differ)."""
    return (seed * 1_000_003 + zlib.crc32(target_id.encode())) % 2**31


@dataclass(frozen=True)
class PlannerSettings:
    """How each target's planner is built and run (the classifier's ``planner``, ``samples``,
    ``seed``, ``deadline`` and planner-option parameters); :meth:`make` is the per-target
    planner factory.  The options (``exploration``, ``estimator``, ``backup``) apply to the
    planners that take them (:data:`~activeclass_ros.core.solvers.PLANNER_OPTIONS`)."""

    planner: str
    samples: int = 1000
    seed: int = 0
    deadline: float = 0.0  # seconds per step; 0: none
    exploration: float = 1.0
    estimator: str = "max"
    backup: str = "bellman"

    @property
    def time_limit(self) -> float | None:
        """The deadline in seconds, ``None`` for none."""
        return self.deadline or None

    @property
    def options(self) -> dict:
        """The options the chosen planner takes, with their values."""
        return {name: getattr(self, name) for name in PLANNER_OPTIONS[self.planner]}

    def make(self, problem: ClassificationProblem, target_id: str) -> Planner:
        """The planner of ``target_id``, seeded with :func:`planner_seed`."""
        return make_planner(self.planner, problem, samples=self.samples, seed=planner_seed(self.seed, target_id),
                            time_limit=self.time_limit, **self.options)


# ---------------------------------------------------------------------------- evaluation
@dataclass
class TargetEpisode:
    """One target in one episode as an evaluator sees it: the decision, once it arrives."""

    attribute: str = ""
    value: str = ""
    outcome: Outcome = Outcome.TIMEOUT  # until a decision arrives
    steps: int = 0
    cost: float = 0.0


class EpisodeLog:
    """Ground truths, decisions and stamps of a run (the demo, a replayed recording).

    Target episodes are keyed ``(target_id, episode)``; stamps are seconds, keyed
    ``(target_id, episode, step)``.  :meth:`summary` is the one summary of
    :mod:`~activeclass_ros.core.summary`, with observation -> action latencies.
    """

    def __init__(self):
        self.truths: dict[tuple[str, int], dict[str, str]] = {}
        self.true_models: dict[tuple[str, int], str] = {}
        self.results: dict[tuple[str, int], TargetEpisode] = {}
        self.observed_at: dict[tuple[str, int, int], float] = {}
        self.acted_at: dict[tuple[str, int, int], tuple[float, float, int]] = {}  # stamp, planning s, simulations

    def expect(self, target_id: str, episode: int) -> None:
        """A target episode that counts (as a TIMEOUT) even if its decision never arrives."""
        self.results.setdefault((target_id, episode), TargetEpisode())

    def truth(self, target_id: str, episode: int, attributes: dict[str, str], model_name: str = "") -> None:
        self.truths[(target_id, episode)] = dict(attributes)
        self.true_models[(target_id, episode)] = model_name

    def decision(self, target_id: str, episode: int, attribute: str, value: str, outcome: Outcome,
                 steps: int, cost: float) -> None:
        self.results[(target_id, episode)] = TargetEpisode(attribute, value, outcome, steps, cost)

    def decided(self, target_id: str, episode: int) -> bool:
        result = self.results.get((target_id, episode))
        return result is not None and result.outcome != Outcome.TIMEOUT

    def observation(self, target_id: str, episode: int, step: int, stamp: float) -> None:
        self.observed_at[(target_id, episode, step)] = stamp

    def action(self, target_id: str, episode: int, step: int, stamp: float, planning_time: float,
               simulations: int = 0) -> None:
        self.acted_at[(target_id, episode, step)] = (stamp, planning_time, simulations)

    def episode_results(self) -> list[EpisodeResult]:
        """Every target episode as the summary counts it, with its timed actions."""
        timed: dict[tuple[str, int], list[tuple[float, float, int]]] = {}
        for (target_id, episode, step), (stamp, planning, simulations) in self.acted_at.items():
            seen = self.observed_at.get((target_id, episode, step))
            if seen is not None:
                timed.setdefault((target_id, episode), []).append((stamp - seen, planning, simulations))
        out = []
        for key, r in self.results.items():
            truth = self.truths.get(key, {})
            latency, planning, simulations = zip(*timed[key]) if key in timed else ((), (), ())
            out.append(EpisodeResult(r.outcome, self.true_models.get(key, ""), truth.get(r.attribute, ""), r.value,
                                     r.cost, r.steps, latency, planning, sum(simulations)))
        return out

    def summary(self, seconds: float = 0.0) -> dict:
        """:func:`~activeclass_ros.core.summary.summarise` of :meth:`episode_results`."""
        return summarise(self.episode_results(), seconds)
