"""Closed-loop evaluation: many episodes of online (receding-horizon) classification.

One episode: the true model ``i`` is drawn from the prior ``b_hat`` (or fixed); from the
initial node the planner picks an action, the true model moves (``sample_world``), the
belief is updated with eq. (2) and the planner is told (``advance``), until the node is
terminal -- the goal ``G`` (a success), leaving ``B_safe`` (``unsafe``), no affordable
action (``cost``) or no step left (``horizon``).  With the true model drawn from the prior,
the success probability of a policy is exactly its value ``P_mu(B_safe U^{<=H} G)``, so the
success rate of the exact policy estimates ``mu*``.

Episodes are independent and seeded: episode ``k`` of seed ``s`` takes its randomness from
``SeedSequence(s, spawn_key=(k,))`` -- one stream for the world, one for the planner (which
is reset with it) -- so the result depends on neither the number of worker processes
(``jobs``) nor the order the episodes run in.
"""

from __future__ import annotations

import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_all_start_methods, get_context

import numpy as np
from tqdm import tqdm

from .planner import Planner, terminal_result
from .problem import ClassificationProblem
from .solvers import make_planner

#: Failure causes, in the order of ``planner.terminal_result``.
FAILURE_CAUSES = ("unsafe", "cost", "horizon")

#: Two-sided normal quantile of the reported 90% interval.
Z90 = 1.6448536269514722


@dataclass(frozen=True)
class Episode:
    """One closed-loop run: how it ended, what it cost, and what planning took."""

    outcome: str  # "goal" or a failure cause
    true_model: int
    cost: float
    steps: int
    latencies: tuple[float, ...]  # seconds of each planning call
    simulations: int  # summed over the episode's decisions

    @property
    def success(self) -> bool:
        return self.outcome == "goal"


@dataclass(frozen=True)
class EvaluationReport:
    """Aggregate of many episodes (all rates over ``episodes``)."""

    episodes: int
    successes: int
    failures: dict[str, int]
    mean_cost: float
    mean_steps: float
    latency_p50: float
    latency_p95: float
    latency_max: float
    decisions: int
    mean_simulations: float  # per decision
    seconds: float
    per_model_success: dict[str, float] = field(default_factory=dict)

    @property
    def success_rate(self) -> float:
        return self.successes / self.episodes

    @property
    def ci90(self) -> tuple[float, float]:
        return wilson_interval(self.successes, self.episodes, Z90)

    def as_dict(self) -> dict:
        return {
            "success_rate": self.success_rate, "ci90": list(self.ci90), "episodes": self.episodes,
            "successes": self.successes, "failures": dict(self.failures), "mean_cost": self.mean_cost,
            "mean_steps": self.mean_steps, "latency_p50": self.latency_p50, "latency_p95": self.latency_p95,
            "latency_max": self.latency_max, "decisions": self.decisions, "mean_simulations": self.mean_simulations,
            "per_model_success": dict(self.per_model_success), "seconds": self.seconds,
        }


def wilson_interval(successes: int, trials: int, z: float = Z90) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (two-sided, normal quantile ``z``)."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    denominator = 1.0 + z * z / trials
    center = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, center - half), min(1.0, center + half))


def episode_streams(seed: int, index: int) -> tuple[np.random.Generator, int]:
    """The world's random generator and the planner's seed for episode ``index``."""
    world, planner = np.random.SeedSequence(seed, spawn_key=(index,)).spawn(2)
    return np.random.default_rng(world), int(planner.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def run_episode(problem: ClassificationProblem, planner: Planner, world_rng: np.random.Generator,
                planner_seed: int | None = None, true_model: int | None = None) -> Episode:
    """One closed-loop episode; the planner is reset (with ``planner_seed``) first."""
    planner.reset(planner_seed)
    model = int(world_rng.choice(problem.n_models, p=problem.priors)) if true_model is None else true_model
    node = problem.root()
    latencies: list[float] = []
    simulations = 0
    while (end := terminal_result(problem, node)) is None:
        result = planner.plan(node)
        latencies.append(result.seconds)
        simulations += result.simulations
        if result.action is None:
            raise RuntimeError(f"planner {planner.name} returned no action at an open node ({result.reason})")
        next_state, observation = problem.sample_world(node.state, model, result.action, world_rng)
        belief = problem.update_belief(node.state, node.belief, result.action, next_state, observation)
        next_node = problem.step_node(node, result.action, next_state, observation, belief)
        planner.advance(node, result.action, next_node)
        node = next_node
    return Episode(end.stats["terminal"], model, node.cost, node.step, tuple(latencies), simulations)


def evaluate(problem: ClassificationProblem, solver: str, *, episodes: int, samples: int | None = None,
             seed: int = 0, jobs: int = 1, true_model: int | None = None, time_limit: float | None = None,
             progress: bool | None = None) -> EvaluationReport:
    """Run ``episodes`` closed-loop episodes of the named planner and aggregate them.

    ``jobs > 1`` spreads the episodes over worker processes (each builds its own planner);
    ``progress`` (default: stderr is a terminal) shows a progress bar.
    """
    if episodes < 1:
        raise ValueError(f"need at least one episode, got {episodes}")
    if true_model is not None and not 0 <= true_model < problem.n_models:
        raise ValueError(f"true model index {true_model} is outside 0..{problem.n_models - 1}")
    jobs = max(1, min(jobs, episodes))
    spec = (solver, samples, time_limit)
    chunks = _chunks(episodes, jobs)
    start = time.perf_counter()
    results: list[Episode] = []
    with tqdm(total=episodes, desc=f"{solver} episodes", unit="ep", file=sys.stderr,
              disable=not (sys.stderr.isatty() if progress is None else progress)) as bar:
        if jobs == 1:
            planner = _build_planner(problem, spec)
            for lo, hi in chunks:
                results += _run_range(problem, planner, true_model, seed, lo, hi)
                bar.update(hi - lo)
        else:
            with ProcessPoolExecutor(jobs, mp_context=_context(), initializer=_init_worker,
                                     initargs=(problem, spec)) as pool:
                futures = [pool.submit(_run_chunk, true_model, seed, lo, hi) for lo, hi in chunks]
                for future, (lo, hi) in zip(futures, chunks):
                    results += future.result()
                    bar.update(hi - lo)
    return summarise(problem, results, time.perf_counter() - start)


def summarise(problem: ClassificationProblem, results: list[Episode], seconds: float) -> EvaluationReport:
    """Aggregate episodes into an :class:`EvaluationReport`."""
    outcomes = [e.outcome for e in results]
    latencies = np.array([t for e in results for t in e.latencies])
    decisions = len(latencies)
    percentile = (lambda q: float(np.percentile(latencies, q))) if decisions else (lambda q: 0.0)
    per_model = {}
    for m, name in enumerate(problem.model_names):
        runs = [e.success for e in results if e.true_model == m]
        if runs:
            per_model[name] = float(np.mean(runs))
    return EvaluationReport(
        episodes=len(results),
        successes=outcomes.count("goal"),
        failures={cause: outcomes.count(cause) for cause in FAILURE_CAUSES},
        mean_cost=float(np.mean([e.cost for e in results])),
        mean_steps=float(np.mean([e.steps for e in results])),
        latency_p50=percentile(50),
        latency_p95=percentile(95),
        latency_max=float(latencies.max()) if decisions else 0.0,
        decisions=decisions,
        mean_simulations=sum(e.simulations for e in results) / max(decisions, 1),
        seconds=seconds,
        per_model_success=per_model,
    )


# ---------------------------------------------------------------------- workers
def _build_planner(problem: ClassificationProblem, spec: tuple) -> Planner:
    solver, samples, time_limit = spec
    return make_planner(solver, problem, samples=samples, seed=0, time_limit=time_limit)


def _run_range(problem: ClassificationProblem, planner: Planner, true_model: int | None, seed: int,
               lo: int, hi: int) -> list[Episode]:
    """Episodes ``lo .. hi - 1`` of ``seed`` with one planner (its caches serve them all)."""
    episodes = []
    for index in range(lo, hi):
        world_rng, planner_seed = episode_streams(seed, index)
        episodes.append(run_episode(problem, planner, world_rng, planner_seed, true_model))
    return episodes


_worker: dict = {}  # the problem and planner of a worker process


def _init_worker(problem: ClassificationProblem, spec: tuple) -> None:
    _worker.update(problem=problem, planner=_build_planner(problem, spec))


def _run_chunk(true_model: int | None, seed: int, lo: int, hi: int) -> list[Episode]:
    return _run_range(_worker["problem"], _worker["planner"], true_model, seed, lo, hi)


def _chunks(episodes: int, jobs: int) -> list[tuple[int, int]]:
    """Episode index ranges: about 8 per worker (balance) and at most 250 episodes each (progress)."""
    size = max(1, min(250, math.ceil(episodes / (8 * jobs))))
    return [(lo, min(lo + size, episodes)) for lo in range(0, episodes, size)]


def _context():
    """Fork where available (workers inherit compiled kernels and loaded models), else spawn."""
    return get_context("fork" if "fork" in get_all_start_methods() else "spawn")
