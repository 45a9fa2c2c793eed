"""MCTS (Algorithm 3) against the exact optimum; the anytime contract; the shared planner interface."""

from __future__ import annotations

import time

import numpy as np
import pytest

from activeclass_ros.core import mcts
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.belief_graph import NOT_EXPANDED
from activeclass_ros.core.mcts import MCTSPlanner
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.core.problem import Node
from activeclass_ros.core.solvers import PLANNER_NAMES, PlannerSettings, make_planner
from activeclass_ros.domains.scenarios import load_problem
from random_models import random_problem
from random_models import RANDOM_CASES

#: The planners that work on any problem ("heuristic" needs the problem's default policy).
SEARCH_PLANNERS = tuple(name for name in PLANNER_NAMES if name != "heuristic")


def test_bellman_backup_converges_to_mu_star(medical, medical_exact):
    """20,000 simulations visit the whole unfolding (1,280 nodes), where the partial Bellman
    backup is the DP of Section 4.1: the root value is ``mu*`` and the action ``mu*``'s, for every
    seed.  300 simulations cover part of it: their error, averaged over 10 seeds, stays small
    (0.014 measured; the bound leaves room for noise and never punishes a smaller error)."""
    def errors(samples):
        results = [MCTSPlanner(medical, samples=samples, seed=seed).plan(medical.root()) for seed in range(10)]
        return [abs(r.value - medical_exact.value) for r in results], {r.action for r in results}

    converged, actions = errors(20000)
    assert max(converged) < 1e-9 and actions == {medical_exact.action}
    assert np.mean(errors(300)[0]) < 0.03


def test_running_mean_backup_converges_from_below(medical, medical_exact):
    """Algorithm 3's running mean averages in the random rollouts: it approaches mu* from below."""
    values = [MCTSPlanner(medical, samples=n, seed=2, backup="mean").plan(medical.root()).value
              for n in (1000, 100_000)]
    assert values[0] < values[1] < medical_exact.value
    assert medical_exact.value - values[1] < 0.015


@pytest.mark.parametrize("seed,options", RANDOM_CASES)
def test_random_models_value_and_action_match_exact(seed, options):
    problem = random_problem(seed, **options)
    exact = solve_exact(problem)
    assert 0.05 < exact.value < 0.99
    result = MCTSPlanner(problem, samples=3000, seed=seed).plan(problem.root())
    assert abs(result.value - exact.value) < 0.02
    assert exact.layers[0].q_values[0][result.action] > exact.value - 0.01


def test_deadline_is_honoured_with_the_best_action_so_far(medical):
    planner = MCTSPlanner(medical, samples=10**9, seed=0, time_limit=0.05)
    start = time.perf_counter()
    result = planner.plan(medical.root())
    assert time.perf_counter() - start < 0.05 + 0.25  # the clock is read every ~2 ms of simulation
    assert 0 < result.simulations < 10**9
    assert result.action in medical.available_actions(medical.root())
    late = planner.plan(medical.root(), deadline=time.perf_counter() - 1.0)  # already past
    assert late.simulations >= 1 and late.action is not None


def test_without_deadline_exactly_the_budget_runs(medical):
    assert MCTSPlanner(medical, samples=777, seed=0).plan(medical.root()).simulations == 777


def test_subtree_of_the_reached_node_is_reused(medical):
    planner = MCTSPlanner(medical, samples=2000, seed=5, keep_statistics=False)
    first = planner.plan(medical.root())
    succ = medical.successors(medical.root(), first.action)
    k = int(np.flatnonzero(medical.outcomes(succ.next_state, succ.next_belief) == Outcome.OPEN)[0])
    child = medical.step_node(medical.root(), first.action, succ.next_state[k], succ.observation[k],
                              succ.next_belief[k])
    visits_before = int(planner.visits[planner.graph.node_id(child)])
    second = planner.plan(child)
    assert visits_before > 0
    assert second.stats["root_visits"] == visits_before + 2000
    planner.reset()
    assert planner.plan(child).stats["root_visits"] == 2000  # a new episode starts afresh


def test_statistics_are_kept_across_episodes(medical, medical_exact):
    """A new episode starts from the statistics of the last (they belong to the belief MDP, not to
    the episode's true model): the root's visits add up and the first decision is warm."""
    planner = MCTSPlanner(medical, samples=300, seed=5)
    first = planner.plan(medical.root())
    planner.reset(seed=6)
    warm = planner.plan(medical.root())
    assert warm.stats["root_visits"] == first.stats["root_visits"] + 300
    cold = MCTSPlanner(medical, samples=300, seed=6).plan(medical.root())
    assert cold.stats["root_visits"] == 300
    for _ in range(20):  # 20 more episodes of 300 simulations: the root estimate closes in on mu*
        planner.reset()
        warm = planner.plan(medical.root())
    assert abs(warm.value - medical_exact.value) < abs(cold.value - medical_exact.value)
    assert abs(warm.value - medical_exact.value) < 0.005


def test_same_seed_same_answer_whatever_the_cache_holds(medical):
    fresh = MCTSPlanner(medical, samples=500, seed=21).plan(medical.root())
    warmed = MCTSPlanner(medical, samples=5000, seed=1, keep_statistics=False)
    warmed.plan(medical.root())  # the belief graph now holds the whole unfolding
    warmed.samples = 500
    warmed.reset(seed=21)
    again = warmed.plan(medical.root())
    assert again.stats["action_values"] == fresh.stats["action_values"]
    assert again.stats["action_visits"] == fresh.stats["action_visits"]
    other = MCTSPlanner(medical, samples=500, seed=22).plan(medical.root())
    assert other.stats["action_visits"] != fresh.stats["action_visits"]


def test_compiled_and_plain_python_kernels_agree(medical, monkeypatch):
    compiled = MCTSPlanner(medical, samples=150, seed=8).plan(medical.root())
    assert hasattr(mcts.search_kernel, "py_func"), "the kernel is not compiled: numba (requirements.txt) is missing"
    monkeypatch.setattr(mcts, "search_kernel", mcts.search_kernel.py_func)
    plain = MCTSPlanner(medical, samples=150, seed=8).plan(medical.root())
    assert plain.stats["action_values"] == compiled.stats["action_values"]
    assert plain.stats["action_visits"] == compiled.stats["action_visits"]


def test_bad_arguments_are_rejected(medical):
    with pytest.raises(ValueError, match="backup"):
        MCTSPlanner(medical, backup="max")
    with pytest.raises(ValueError, match="at least one simulation"):
        MCTSPlanner(medical, samples=0)


# ---------------------------------------------------------------------- the shared interface
def terminal_nodes(problem) -> dict[Outcome, Node]:
    """A node of the medical example for each reason a planner cannot act."""
    s1, s3 = problem.model.state_index["s1"], problem.model.state_index["s3"]
    return {
        Outcome.CLASSIFIED: Node(s1, np.array([0.9, 0.1]), 0.0, 0),  # b(1) >= lambda_1 = 0.8
        Outcome.UNSAFE: Node(s3, problem.priors.copy(), 0.0, 0),  # s3 is outside B_safe
        Outcome.HORIZON_REACHED: Node(s1, problem.priors.copy(), 0.0, problem.horizon),
        Outcome.COST_EXHAUSTED: Node(s1, problem.priors.copy(), problem.cost_bound + 0.5, 0),  # even a3 (cost 0)
    }


@pytest.mark.parametrize("name", SEARCH_PLANNERS)
@pytest.mark.parametrize("outcome", [Outcome.CLASSIFIED, Outcome.UNSAFE, Outcome.HORIZON_REACHED,
                                     Outcome.COST_EXHAUSTED])
def test_planner_at_a_terminal_or_action_less_node_answers_clearly(medical, name, outcome):
    planner = make_planner(PlannerSettings(name, samples=50, seed=0), medical)
    result = planner.plan(terminal_nodes(medical)[outcome])
    assert result.action is None
    assert result.outcome == outcome and result.reason.startswith(outcome.name.split("_")[0].lower())
    assert result.value == (1.0 if outcome == Outcome.CLASSIFIED else 0.0)


@pytest.mark.parametrize("name", SEARCH_PLANNERS)
def test_every_planner_returns_an_available_action_and_a_probability(medical, medical_exact, name):
    result = make_planner(PlannerSettings(name, samples=300, seed=0), medical).plan(medical.root())
    assert result.action in medical.available_actions(medical.root())
    assert result.seconds > 0.0
    assert abs(result.value - medical_exact.value) < 0.05
    assert (result.simulations > 0) == (name != "exact")


# ---------------------------------------------------------------------- the problem's rollout hook
def wildlife(rollout_hook: bool = True, horizon: int = 20):
    problem = load_problem("wildlife", {"grid_size": 8, "seed": 3, "horizon": horizon})
    if not rollout_hook:
        problem.rollout = None  # hides the hook: rollouts enumerate successors through the graph
    return problem


def test_rollout_hook_simulates_the_leaves_outside_the_graph():
    problem = wildlife()
    calls = []
    hook = problem.rollout
    problem.rollout = lambda node, rng: calls.append(node.step) or hook(node, rng)
    planner = MCTSPlanner(problem, samples=300, seed=4)
    hooked = planner.plan(problem.root())
    leaves = np.flatnonzero((planner.visits > 0) & (planner.graph.first_edge == NOT_EXPANDED).all(axis=1))
    assert 0 < len(calls) <= 300 and len(calls) >= len(leaves)  # a leaf's one visit is its rollout
    plain = MCTSPlanner(wildlife(rollout_hook=False), samples=300, seed=4).plan(problem.root())
    assert hooked.stats["graph_nodes"] * 4 < plain.stats["graph_nodes"]
    again = MCTSPlanner(problem, samples=300, seed=4).plan(problem.root())  # the graph now warm in neither
    assert again.stats["action_values"] == hooked.stats["action_values"]
    assert again.stats["action_visits"] == hooked.stats["action_visits"]


@pytest.mark.parametrize("rollout_hook", [True, False])
def test_first_simulation_estimates_the_random_policy_after_the_first_action(rollout_hook):
    """A one-simulation search values action 0 by one rollout from the child it draws: over
    many seeds its mean is the value of "action 0, then the rollout policy" (the hook's default
    policy, or random moves through the graph), estimated directly."""
    horizon = 6 if rollout_hook else 20  # the default policy classifies within 20 steps every time
    problem = wildlife(rollout_hook, horizon)
    planner = MCTSPlanner(problem, samples=1, seed=0, keep_statistics=False)
    returns = []
    for seed in range(400):
        planner.reset(seed=seed)
        returns.append(planner.plan(problem.root()).stats["action_values"][0])
    rng, hooked = np.random.default_rng(99), wildlife(horizon=horizon)
    direct = []
    for _ in range(2000):
        node = problem.sample_successor(problem.root(), 0, rng)
        if rollout_hook:
            direct.append(hooked.rollout(node, rng)[0])
            continue
        while problem.outcome(node) == Outcome.OPEN:
            node = problem.sample_successor(node, int(rng.integers(problem.n_actions)), rng)
        direct.append(float(problem.outcome(node) == Outcome.CLASSIFIED))
    assert 0.2 < np.mean(direct) < 0.8
    error = np.hypot(np.std(returns) / np.sqrt(len(returns)), np.std(direct) / np.sqrt(len(direct)))
    assert abs(np.mean(returns) - np.mean(direct)) < 4 * error
