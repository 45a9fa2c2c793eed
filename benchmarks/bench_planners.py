"""Benchmark of CB-AMS and MCTS against pomdp-py's POMCP on the medical example; prints one JSON object.

Side by side in one run, on the paper's medical problem (H = 6, lambda = (0.8, 0.7), unsafe
s3, D = 10, mu* = 0.7588):

* ``simulation_rate``: simulations per second of one decision at the initial node for
  N = 100, 1000, 10000 (median of ``--repeat`` decisions).  pomdp-py's POMCP starts each
  decision from a fresh tree and particle belief.  Our MCTS is timed ``cold`` (a fresh
  planner: its belief graph is empty, so the decision also enumerates the successor
  distributions it needs) and ``steady`` (the graph filled by earlier decisions and the
  statistics reset, which is what every decision after the first few episodes of a closed
  loop costs; the planner keeps its statistics across episodes by default, which makes
  later decisions warmer still).  ``--rates-only`` measures just these rates (seconds): the
  issue-12 target is a cold decision at N = 1000 at >= 10x POMCP's rate.
* ``closed_loop``: success rate (90% Wilson interval), mean cost and steps, failure causes,
  planning latency and wall time of ``--episodes`` episodes at N = ``--samples`` for both,
  with the same true models and world randomness (episode ``k`` of seed ``s`` draws them
  from the same stream), plus ``--long-episodes`` episodes of our MCTS for the test
  "not statistically below mu*".
* ``cb_ams``: CB-AMS root estimates at N_i = 300 (both estimators, ``--ams-seeds`` seeds).
* ``pomdp_py_tiger_per_second``: pomdp-py's own Tiger example (POMCP, depth 6), to tell a
  slow machine from a slow model.

POMCP model (posterior carried in the state, so its optimum is the paper's objective): a
state is ``(true model i, s, b, e, k, end)`` with ``b`` the posterior of eq. (2); taking
``a`` moves ``s`` by ``T_i``, updates ``b``, ``e`` and ``k``; entering ``G`` (safely) pays 1
and ends; leaving ``B_safe``, an action with ``e + C(s, a) > D`` (Algorithm 2's rule) or
``k = H`` ends with 0.  Ended states are absorbing.  The observation is the next state.
POMCP uses ``exploration_const = sqrt(2)`` (UCB1, as ours with exploration 1), no
discount, ``max_depth = H`` and ``--particles`` particles; if the real observation was
never simulated ("particle deprivation") its belief is rebuilt from the exact posterior
and the event counted.

Usage: ``python benchmarks/bench_planners.py [--jobs 2] [--episodes 2000] [--long-episodes 10000]``
(``--quick`` for a smoke run).  Timings are wall-clock: run on a quiet machine.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import platform
import random
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import numpy as np
import pomdp_py
from tqdm import tqdm

from activeclass_ros.core.ams import ESTIMATORS, CBAMSPlanner
from activeclass_ros.core.episode import EpisodeResult, ModelWorld, episode_streams, play_episode
from activeclass_ros.core.solvers import PlannerSettings
from activeclass_ros.scaleout.evaluate import evaluate
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.mcts import MCTSPlanner
from activeclass_ros.core.model import THRESHOLD_TOLERANCE
from activeclass_ros.core.planner import Planner, PlanResult
from activeclass_ros.core.problem import _cost_slack
from activeclass_ros.core.summary import summarise
from activeclass_ros.domains.scenarios import load_problem
from timing import median_seconds

#: The issue's targets.
MCTS_RATE_FACTOR = 5.0  # MCTS simulations per second over POMCP's, same run
COLD_RATE_FACTOR = 10.0  # a cold first MCTS decision at N = 1000 over POMCP's rate, same run (issue 12)
CLOSED_LOOP_SECONDS = 60.0  # 2000 episodes at N = 1000 on 2 cores
AMS_TOLERANCE = 0.02  # |CB-AMS(N_i = 300) - mu*|


# ---------------------------------------------------------------------- pomdp-py model
class BeliefState(pomdp_py.State):
    """``(true model, s, posterior, cost, step, end)``; ``end`` is "" while open, else the outcome."""

    def __init__(self, model: int, state: int, belief: tuple, cost: float, step: int, end: str = ""):
        self.model, self.state, self.belief, self.cost, self.step, self.end = model, state, belief, cost, step, end
        self._hash = hash((model, state, belief, cost, step, end))

    def __hash__(self):
        return self._hash

    def __deepcopy__(self, memo):  # immutable: POMCP's copies of the root belief may share it
        return self

    def __eq__(self, other):
        return isinstance(other, BeliefState) and self._hash == other._hash and (
            (self.model, self.state, self.belief, self.cost, self.step, self.end)
            == (other.model, other.state, other.belief, other.cost, other.step, other.end))


class StateObservation(pomdp_py.Observation):
    def __init__(self, state: int):
        self.state = state

    def __hash__(self):
        return self.state

    def __eq__(self, other):
        return isinstance(other, StateObservation) and self.state == other.state


class MedicalAction(pomdp_py.Action):
    def __init__(self, index: int, name: str):
        self.index, self.name = index, name

    def __hash__(self):
        return self.index

    def __eq__(self, other):
        return isinstance(other, MedicalAction) and self.index == other.index


class Tables:
    """Plain-Python tables of an explicit problem (fast for pomdp-py's per-step model calls)."""

    def __init__(self, problem):
        model = problem.model
        if model.observation_prob is not None or len(problem.bound_lower):
            raise ValueError("the POMCP model of this benchmark covers models without observations or belief bounds")
        self.n_models, self.horizon = problem.n_models, problem.horizon
        self.limit = problem.cost_bound + _cost_slack(problem.cost_bound)
        self.costs = model.costs.tolist()
        self.unsafe = set(np.flatnonzero(problem.unsafe_states(np.arange(model.n_states))).tolist())
        self.goal_models = [np.flatnonzero(row).tolist() for row in problem.goal_matrix]
        self.goal_thresholds = (problem.goal_thresholds - THRESHOLD_TOLERANCE).tolist()
        dense = [[model.transition_matrix(i, a) for a in range(model.n_actions)] for i in range(model.n_models)]
        self.successors = [[[np.flatnonzero(dense[i][a][s]).tolist() for a in range(model.n_actions)]
                            for s in range(model.n_states)] for i in range(model.n_models)]
        self.cumulative = [[[np.cumsum(dense[i][a][s][np.flatnonzero(dense[i][a][s])]).tolist()
                             for a in range(model.n_actions)] for s in range(model.n_states)]
                           for i in range(model.n_models)]
        self.likelihood = [[[[dense[i][a][s][t] for i in range(model.n_models)] for t in range(model.n_states)]
                            for a in range(model.n_actions)] for s in range(model.n_states)]

    def step(self, state: BeliefState, action: int) -> BeliefState:
        if state.end:
            return state
        s = state.state
        cost = state.cost + self.costs[s][action]
        if cost > self.limit:
            return BeliefState(state.model, s, state.belief, state.cost, state.step, "cost")
        successors, cumulative = self.successors[state.model][s][action], self.cumulative[state.model][s][action]
        u, k = random.random() * cumulative[-1], 0
        while k < len(cumulative) - 1 and u >= cumulative[k]:
            k += 1
        s_next = successors[k]
        joint = [b * t for b, t in zip(state.belief, self.likelihood[s][action][s_next])]
        total = sum(joint)
        belief = tuple(x / total for x in joint)
        step = state.step + 1
        if s_next in self.unsafe:
            end = "unsafe"
        elif any(sum(belief[i] for i in models) >= threshold
                 for models, threshold in zip(self.goal_models, self.goal_thresholds)):
            end = "goal"
        else:
            end = "horizon" if step >= self.horizon else ""
        return BeliefState(state.model, s_next, belief, cost, step, end)


class TransitionModel(pomdp_py.TransitionModel):
    def __init__(self, tables: Tables):
        self.tables = tables

    def sample(self, state, action):
        return self.tables.step(state, action.index)


class ObservationModel(pomdp_py.ObservationModel):
    def sample(self, next_state, action):
        return StateObservation(next_state.state)

    def probability(self, observation, next_state, action):
        return float(observation.state == next_state.state)


class RewardModel(pomdp_py.RewardModel):
    def sample(self, state, action, next_state):
        return 1.0 if next_state.end == "goal" and not state.end else 0.0


class RandomPolicy(pomdp_py.RolloutPolicy):
    def __init__(self, actions):
        self.actions = actions

    def sample(self, state):
        return random.choice(self.actions)

    def rollout(self, state, history=None):
        return random.choice(self.actions)

    def get_all_actions(self, state=None, history=None):
        return self.actions


class POMCPBaseline:
    """One POMCP agent per episode over the tables of ``problem``."""

    def __init__(self, problem, samples: int, particles: int):
        self.problem, self.samples, self.particles = problem, samples, particles
        self.tables = Tables(problem)
        self.actions = [MedicalAction(a, name) for a, name in enumerate(problem.action_names)]
        self.policy = RandomPolicy(self.actions)

    def particles_of(self, node) -> pomdp_py.Particles:
        """A particle belief of ``node``: true models drawn from its exact posterior."""
        belief = tuple(float(b) for b in node.belief)
        models = random.choices(range(self.tables.n_models), weights=belief, k=self.particles)
        return pomdp_py.Particles([BeliefState(m, node.state, belief, node.cost, node.step) for m in models])

    def new_agent(self, node):
        return pomdp_py.Agent(self.particles_of(node), self.policy, TransitionModel(self.tables), ObservationModel(),
                              RewardModel())

    def new_planner(self):
        return pomdp_py.POMCP(max_depth=self.problem.horizon, discount_factor=1.0, num_sims=self.samples,
                              exploration_const=math.sqrt(2), rollout_policy=self.policy, show_progress=False)

    def episode(self, seed: int, index: int) -> tuple[EpisodeResult, int]:
        """One closed-loop episode (the same loop and world stream as ``evaluation``); returns it and
        the particle deprivations."""
        world_rng, planner_seed = episode_streams(seed, index)
        planner = POMCPPlanner(self)
        result = play_episode(self.problem, planner, ModelWorld(self.problem, world_rng), planner_seed)
        return result, planner.deprived


class POMCPPlanner(Planner):
    """pomdp-py's POMCP behind the :class:`Planner` interface, so the one episode loop runs it.

    Each decision after the first updates the agent's history and tree with the executed action
    and the observed state; an observation POMCP never simulated restarts it from the exact
    posterior (a particle deprivation, counted).
    """

    name = "pomcp"

    def __init__(self, baseline: POMCPBaseline):
        super().__init__(baseline.problem)
        self.baseline = baseline
        self.deprived = 0
        self.agent = self.pomcp = None
        self.last_action: int | None = None

    def reset(self, seed: int | None = None) -> None:
        random.seed(seed)
        root = self.problem.root()
        self.agent, self.pomcp, self.last_action = self.baseline.new_agent(root), self.baseline.new_planner(), None

    def _plan(self, node, deadline):
        if self.last_action is not None:
            action, observed = self.baseline.actions[self.last_action], StateObservation(node.state)
            self.agent.update_history(action, observed)
            try:
                self.pomcp.update(self.agent, action, observed)
            except ValueError:  # the observation was never simulated: restart from the exact posterior
                self.deprived += 1
                self.agent, self.pomcp = self.baseline.new_agent(node), self.baseline.new_planner()
        self.last_action = self.pomcp.plan(self.agent).index
        return PlanResult(self.last_action, float("nan"), self.baseline.samples)


_baseline: POMCPBaseline | None = None


def _pomcp_init(problem, samples: int, particles: int) -> None:
    global _baseline
    _baseline = POMCPBaseline(problem, samples, particles)


def _pomcp_range(seed: int, lo: int, hi: int) -> list[tuple[EpisodeResult, int]]:
    with contextlib.redirect_stdout(io.StringIO()):  # pomdp-py prints every particle reinvigoration
        return [_baseline.episode(seed, k) for k in range(lo, hi)]


def pomcp_closed_loop(problem, samples: int, particles: int, episodes: int, seed: int, jobs: int) -> dict:
    start = time.perf_counter()
    size = max(1, min(50, math.ceil(episodes / (8 * jobs))))
    ranges = [(lo, min(lo + size, episodes)) for lo in range(0, episodes, size)]
    results = []
    with ProcessPoolExecutor(jobs, mp_context=get_context("fork"), initializer=_pomcp_init,
                             initargs=(problem, samples, particles)) as pool, \
            tqdm(total=episodes, desc="pomdp-py episodes", file=sys.stderr, disable=not sys.stderr.isatty()) as bar:
        for future, (lo, hi) in zip([pool.submit(_pomcp_range, seed, lo, hi) for lo, hi in ranges], ranges):
            results += future.result()
            bar.update(hi - lo)
    report = summarise([e for e, _ in results], time.perf_counter() - start)
    return {**report, "particle_deprivations": sum(d for _, d in results)}


# ---------------------------------------------------------------------- measurements
def simulation_rates(problem, samples_list, repeat: int, particles: int) -> list[dict]:
    root = problem.root()
    rows = []
    for n in tqdm(samples_list, desc="simulation rate", file=sys.stderr, disable=not sys.stderr.isatty()):
        baseline = POMCPBaseline(problem, n, particles)
        random.seed(0)
        agents = [baseline.new_agent(root) for _ in range(repeat)]
        pomcp = median_seconds(lambda: baseline.new_planner().plan(agents.pop()), repeat)
        cold_planners = [MCTSPlanner(problem, samples=n, seed=k) for k in range(repeat)]
        cold = median_seconds(lambda: cold_planners.pop().plan(root), repeat)
        steady_planner = MCTSPlanner(problem, samples=20_000, seed=0, keep_statistics=False)
        steady_planner.plan(root)  # fills the belief graph, as earlier decisions of a closed loop do
        steady_planner.samples = n
        seeds = iter(range(1, repeat + 1))
        steady = median_seconds(lambda: (steady_planner.reset(next(seeds)), steady_planner.plan(root)), repeat)
        rows.append({"samples": n, "pomcp_per_second": n / pomcp, "mcts_cold_per_second": n / cold,
                     "mcts_steady_per_second": n / steady, "steady_over_pomcp": pomcp / steady,
                     "cold_over_pomcp": pomcp / cold})
    return rows


def tiger_rate(samples: int = 5000) -> float:
    """pomdp-py's own Tiger example (POMCP, depth 6, 1000 particles): calibrates this machine."""
    from pomdp_py.problems.tiger.tiger_problem import TigerProblem
    tiger = TigerProblem.create("tiger-left", 0.5, 0.15)
    tiger.agent.set_belief(pomdp_py.Particles.from_histogram(tiger.agent.belief, num_particles=1000), prior=True)
    planner = pomdp_py.POMCP(max_depth=6, discount_factor=0.95, num_sims=samples, exploration_const=50,
                             rollout_policy=tiger.agent.policy_model, show_progress=False)
    return samples / median_seconds(lambda: planner.plan(tiger.agent), 1)


def cb_ams_estimates(problem, exact_value: float, seeds: int) -> dict:
    out = {}
    for estimator in ESTIMATORS:
        start = time.perf_counter()
        values = [CBAMSPlanner(problem, samples=300, seed=s, estimator=estimator).plan(problem.root()).value
                  for s in range(seeds)]
        out[estimator] = {"mean": float(np.mean(values)), "sd": float(np.std(values)),
                          "error": float(np.mean(values) - exact_value),
                          "seconds_per_estimate": (time.perf_counter() - start) / seeds}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--samples", type=int, default=1000, help="N of the closed loops")
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--long-episodes", type=int, default=10_000)
    parser.add_argument("--rates", type=int, nargs="+", default=[100, 1000, 10_000])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--ams-seeds", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="smoke run: 60 episodes, 3 repeats")
    parser.add_argument("--rates-only", action="store_true",
                        help="only the simulation rates (with the cold-decision target), no closed loops")
    args = parser.parse_args()
    if args.quick:
        args.episodes, args.long_episodes, args.repeat, args.ams_seeds = 60, 120, 3, 2
    problem = load_problem("medical")
    exact = solve_exact(problem)
    result = {"benchmark": "planners", "model": problem.name, "horizon": problem.horizon, "mu_star": exact.value,
              "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "load_average": os.getloadavg()}}
    result["simulation_rate"] = simulation_rates(problem, args.rates, args.repeat, args.particles)
    cold = [r["cold_over_pomcp"] for r in result["simulation_rate"] if r["samples"] == 1000]
    result["cold_target"] = {"samples": 1000, "cold_over_pomcp": cold[0] if cold else None,
                             "limit": COLD_RATE_FACTOR, "met": bool(cold) and cold[0] >= COLD_RATE_FACTOR}
    if args.rates_only:
        result["load_average_after"] = os.getloadavg()
        print(json.dumps(result))
        return
    result["pomdp_py_tiger_per_second"] = tiger_rate()
    result["cb_ams"] = cb_ams_estimates(problem, exact.value, args.ams_seeds)
    mcts = evaluate(problem, PlannerSettings("mcts", samples=args.samples), episodes=args.episodes, seed=args.seed, jobs=args.jobs)
    pomcp = pomcp_closed_loop(problem, args.samples, args.particles, args.episodes, args.seed, args.jobs)
    long = evaluate(problem, PlannerSettings("mcts", samples=args.samples), episodes=args.long_episodes, seed=args.seed + 1, jobs=args.jobs)
    result["closed_loop"] = {"samples": args.samples, "jobs": args.jobs, "mcts": mcts, "pomcp": pomcp,
                             "mcts_long": long}
    result["targets"] = {
        "mcts_rate_over_pomcp_steady": min(r["steady_over_pomcp"] for r in result["simulation_rate"]),
        "mcts_rate_met": all(r["steady_over_pomcp"] >= MCTS_RATE_FACTOR for r in result["simulation_rate"]),
        "mcts_closed_loop_not_below_mu_star": long["classified_ci90"][1] >= exact.value,
        "mcts_closed_loop_seconds": mcts["seconds"],
        "mcts_closed_loop_seconds_met": args.episodes < 2000 or mcts["seconds"] < CLOSED_LOOP_SECONDS,
        "cb_ams_error": result["cb_ams"]["max"]["error"],
        "cb_ams_met": abs(result["cb_ams"]["max"]["error"]) <= AMS_TOLERANCE,
        "load_average_after": os.getloadavg(),
    }
    print(json.dumps(result))


if __name__ == "__main__":
    main()
