"""What a task is: blocks of seeded episodes of one or more jobs, and how a worker runs them.

An :class:`EpisodeJob` is ``episodes`` closed-loop episodes of one planner on one problem,
cut into fixed *blocks* of ``batch`` consecutive episode indices.  Each block runs with a
planner of its own, built fresh for it, and episode ``k`` is
:func:`~activeclass_ros.core.episode.seeded_episode` ``(seed, k)``.  The sampling
planners keep their belief graph from one episode to the next (that reuse makes them several
times faster), and the graph's node merging lets an episode depend on the episodes before it
in its block -- so the blocks are part of a job's definition: a result depends on the job,
its ``batch`` and ``k`` only, not on the worker, the task a block travels in or the order the
tasks finish in.  (A planner stopped by a wall-clock ``time_limit`` rather than by its
``samples`` is the exception: how many simulations fit depends on the machine.)

Everything a task needs travels with it, pickled: the jobs (each its problem, or a
:class:`ScenarioRef` that the worker loads, and its
:class:`~activeclass_ros.core.solvers.PlannerSettings`) and the blocks.  A
worker loads a referenced problem once (:func:`problem_of`, keyed by the job's ``token``) and
warms a planner up once per kind of problem and planner (:func:`fresh_planner`: the compiled
kernels are loaded outside any timed decision), so start-up is paid once per worker, not per
episode -- and local workers, forked from a process that did both (:func:`prepare`), not at
all.
"""

from __future__ import annotations

import math
import time
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Container, Sequence

from ..core.episode import EpisodeResult, seeded_episode
from ..core.planner import Planner
from ..core.problem import ClassificationProblem
from ..core.solvers import PlannerSettings, load_kernels, make_planner
from ..domains.scenarios import load_problem

#: Episodes per block (one planner each) unless a job says otherwise.
BATCH = 50
#: Tasks per worker when there are enough blocks (balances uneven episode lengths).
TASKS_PER_WORKER = 8
#: At most this many episodes per task (progress and results arrive at least this often).
MAX_TASK_EPISODES = 250
#: Loaded problems a worker keeps.
KEPT = 4


@dataclass(frozen=True)
class ScenarioRef:
    """A problem a worker loads itself (:func:`~activeclass_ros.domains.scenarios.load_problem`):
    a scenario name with overrides -- a few bytes on the wire instead of the problem's arrays."""

    scenario: str
    overrides: tuple[tuple[str, Any], ...] = ()

    def load(self) -> ClassificationProblem:
        return load_problem(self.scenario, dict(self.overrides))


@dataclass(frozen=True)
class EpisodeJob:
    """``episodes`` seeded episodes (indices ``0 .. episodes - 1``) of ``planner`` on ``problem``,
    in blocks of ``batch`` (one fresh planner each).

    ``name`` is unique within a run and keys the job's lines in a results file;
    ``identity`` (JSON) says what the problem is there, so that ``--resume`` refuses a file
    written for other settings (default: the problem's name, H and D; a scenario reference
    describes itself).  ``token`` keys the worker's prepared planner.
    """

    name: str
    problem: ClassificationProblem | ScenarioRef
    planner: PlannerSettings
    seed: int
    episodes: int
    true_model: int | None = None
    identity: dict | None = None
    batch: int = BATCH
    token: str = field(default_factory=lambda: uuid.uuid4().hex, compare=False)

    def describe(self) -> dict:
        """What the results file records for the job (everything but the episode count)."""
        if self.identity is not None:
            problem = self.identity
        elif isinstance(self.problem, ScenarioRef):
            problem = {"scenario": self.problem.scenario, "overrides": dict(self.problem.overrides)}
        else:
            problem = {"problem": self.problem.name, "horizon": self.problem.horizon,
                       "cost_bound": self.problem.cost_bound}
        return {"problem": problem, "planner": self.planner.describe(), "seed": self.seed,
                "true_model": self.true_model, "batch": self.batch}

    def blocks(self) -> list[range]:
        """The job's blocks: consecutive episode indices, ``batch`` each (the last may be shorter)."""
        if self.batch < 1:
            raise ValueError(f"job {self.name}: batch must be at least 1, got {self.batch}")
        return [range(lo, min(lo + self.batch, self.episodes)) for lo in range(0, self.episodes, self.batch)]


@dataclass(frozen=True)
class Task:
    """One Dask task: whole blocks of one or more jobs."""

    blocks: tuple[tuple[EpisodeJob, range], ...]

    @property
    def episodes(self) -> int:
        return sum(len(block) for _, block in self.blocks)


@dataclass(frozen=True)
class TaskResult:
    """What a task returns: ``(job name, episode index, result)`` per episode, and its seconds."""

    episodes: tuple[tuple[str, int, EpisodeResult], ...]
    seconds: float


def plan_tasks(jobs: Sequence[EpisodeJob], done: Container[tuple[str, int]], workers: int) -> list[Task]:
    """Tasks for every block of ``jobs`` with an episode not in ``done``, in job and block order.

    A block is never split (a partly done one runs again whole; its episodes come out the
    same).  A task holds about ``todo / (TASKS_PER_WORKER * workers)`` episodes (at least one
    block, at most :data:`MAX_TASK_EPISODES` unless a block is larger) and may span jobs, so
    a sweep of many one-episode jobs (the wildlife layouts) still makes few tasks.
    """
    todo = [(job, block) for job in jobs for block in job.blocks()
            if any((job.name, k) not in done for k in block)]
    size = max(1, min(MAX_TASK_EPISODES,
                      math.ceil(sum(len(b) for _, b in todo) / (TASKS_PER_WORKER * max(1, workers)))))
    tasks, current, filled = [], [], 0
    for job, block in todo:
        if current and filled + len(block) > size:
            tasks.append(Task(tuple(current)))
            current, filled = [], 0
        current.append((job, block))
        filled += len(block)
    if current:
        tasks.append(Task(tuple(current)))
    return tasks


_problems: OrderedDict[str, ClassificationProblem] = OrderedDict()


def problem_of(job: EpisodeJob) -> ClassificationProblem:
    """The job's problem in this process (a referenced one is loaded on first use, then kept)."""
    if not isinstance(job.problem, ScenarioRef):
        return job.problem
    if job.token not in _problems:
        _problems[job.token] = job.problem.load()
        while len(_problems) > KEPT:
            _problems.popitem(last=False)
    _problems.move_to_end(job.token)
    return _problems[job.token]


_warmed: set[tuple[str, str]] = set()


def _kind(job: EpisodeJob) -> tuple[str, str]:
    """The kind of problem (a referenced scenario's name, else the problem's class) and planner:
    what decides which kernels run, with which argument types."""
    problem = job.problem.scenario if isinstance(job.problem, ScenarioRef) else type(job.problem).__qualname__
    return problem, job.planner.planner


def _warm_up(job: EpisodeJob) -> None:
    """Load the kernels of the job's kind (:func:`_kind`) once per process
    (:func:`~activeclass_ros.core.solvers.load_kernels`: a throw-away run on the job's
    problem), so that a wall-clock ``time_limit`` never counts loading or compilation and
    results do not depend on the worker."""
    if _kind(job) not in _warmed:
        load_kernels(job.planner, problem_of(job))
        _warmed.add(_kind(job))


def fresh_planner(job: EpisodeJob, problem: ClassificationProblem) -> Planner:
    """A new planner for a block (the first of its kind in this process after :func:`_warm_up`)."""
    _warm_up(job)
    return make_planner(job.planner, problem)


def prepare(task: Task) -> None:
    """Warm up every kind of job of the task in this process, before local workers are forked
    from it (:class:`~activeclass_ros.scaleout.cluster.Cluster`): each worker then starts with
    the kernels loaded instead of loading them again.  Only the first job of a kind has its
    problem loaded here."""
    for job, _ in task.blocks:
        _warm_up(job)


def run_task(task: Task) -> TaskResult:
    """Run one task (on a worker, or in this process): each block with a fresh planner, in order."""
    start = time.perf_counter()
    out = []
    for job, block in task.blocks:
        problem = problem_of(job)
        planner = fresh_planner(job, problem)
        out += [(job.name, k, seeded_episode(problem, planner, job.seed, k, job.true_model)) for k in block]
    return TaskResult(tuple(out), time.perf_counter() - start)
