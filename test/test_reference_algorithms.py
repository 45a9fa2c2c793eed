"""The compiled CB-AMS and MCTS kernels against their plain Python references (core/reference_*.py).

Both sides draw from a :class:`UniformStream` of the same seed, in the same order, on the same
belief graph (the planner's), so the statistics must agree node by node: every count exactly,
every value up to round-off (the kernels keep ``N Q`` sums, the references keep ``Q``;
``VALUE_TOLERANCE``), and both streams must have consumed the same numbers.  Episodes of a few
decisions check the reuse of the memo (CB-AMS) and of the subtree (MCTS) across decisions.
Then both are compared with the exact ``mu*`` of the medical example.
"""

from __future__ import annotations

import numpy as np
import pytest

from activeclass_ros.core.ams import CBAMSPlanner
from activeclass_ros.core.belief_graph import UNAVAILABLE
from activeclass_ros.core.kernels import UniformStream
from activeclass_ros.core.mcts import MCTSPlanner
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.core.reference_ams import Memo, cb_ams
from activeclass_ros.core.reference_mcts import SearchTree, search
from activeclass_ros.domains.scenarios import load_problem
from random_models import random_problem

#: Round-off between a kernel's ``total / count`` and a reference's ``Q`` (values are in [0, 1]).
VALUE_TOLERANCE = 0.0

#: Decisions per compared episode: the later ones reuse what the earlier ones learnt.
DECISIONS = 3


def problem_named(name: str):
    if name == "medical":
        return load_problem("medical")
    if name.startswith("random"):
        seed, option = name.split(":")[1:]
        return random_problem(int(seed), **({option: True} if option else {}))
    if name == "intruder":
        return load_problem("intruder")
    return load_problem("wildlife", {"grid_size": 8, "seed": 3, **({"horizon": 5} if name == "wildlife-short" else {})})


def same_stream_position(a: UniformStream, b: UniformStream) -> bool:
    return a.rng.bit_generator.state == b.rng.bit_generator.state and a.cursor[0] == b.cursor[0]


def play(problem, planner, seed: int, compare) -> int:
    """Plan along an episode of up to :data:`DECISIONS` decisions, calling ``compare(node, result)``
    after each; the next node is drawn from eq. (1) under the planner's action.  Returns the decisions."""
    rng, node = np.random.default_rng(seed), problem.root()
    for decision in range(DECISIONS):
        result = planner.plan(node)
        if result.action is None:
            return decision
        compare(node, result)
        node = problem.sample_successor(node, result.action, rng)
    return DECISIONS


# ---------------------------------------------------------------------- CB-AMS (Algorithm 2)
@pytest.mark.parametrize("name,samples,estimator", [
    ("medical", 40, "max"), ("medical", 40, "paper"), ("medical", 40, "backup"), ("random:1:observations", 30, "max"),
    ("random:4:multi_attribute", 30, "paper"), ("random:1:observations", 30, "backup"), ("intruder", 6, "max"),
    ("intruder", 6, "backup"), ("wildlife-short", 4, "max")])
def test_cb_ams_kernel_builds_the_reference_recursions_estimates(name, samples, estimator):
    problem = problem_named(name)
    seed = 7
    planner = CBAMSPlanner(problem, samples=samples, seed=seed, estimator=estimator)
    memo, uniforms = Memo(), UniformStream(seed)

    def compare(node, result):
        root = planner.graph.node_id(node)
        drawn_before = sum(int(c.sum()) for c in memo.count.values())
        value = cb_ams(planner.graph, root, samples, memo, uniforms, estimator=estimator)
        drawn = sum(int(c.sum()) for c in memo.count.values()) - drawn_before
        assert result.simulations == drawn  # a memoised node costs no sample, in both
        assert result.value == pytest.approx(value, abs=VALUE_TOLERANCE)
        assert same_stream_position(planner.uniforms, uniforms)
        finished = np.flatnonzero(~np.isnan(planner.value[: planner.graph.n_nodes])
                                  & (planner.graph.outcome[: planner.graph.n_nodes] == Outcome.OPEN))
        assert sorted(memo.value) == finished.tolist()  # the same nodes were estimated
        for g in finished:
            assert planner.count[g].tolist() == memo.count[g].tolist()
            np.testing.assert_allclose(planner.total[g], memo.total[g], rtol=0, atol=VALUE_TOLERANCE)
            assert planner.value[g] == pytest.approx(memo.value[g], abs=VALUE_TOLERANCE)

    assert play(problem, planner, seed, compare) >= 1


# ---------------------------------------------------------------------- MCTS (Algorithm 3)
@pytest.mark.parametrize("name,samples,backup", [
    ("medical", 500, "bellman"), ("medical", 500, "mean"), ("random:0:", 300, "bellman"),
    ("random:8:observations", 300, "mean"), ("intruder", 300, "bellman"), ("wildlife", 200, "bellman"),
    ("wildlife-unhooked", 100, "bellman")])
def test_mcts_kernel_builds_the_reference_search_tree(name, samples, backup):
    problem = problem_named(name)
    if name == "wildlife-unhooked":
        problem.rollout = None  # hides the hook: the Rao-Blackwellised rollout through the graph
    seed = 5
    planner = MCTSPlanner(problem, samples=samples, seed=seed, backup=backup)
    uniforms = UniformStream(seed)
    hook = getattr(problem, "rollout", None)
    tree = SearchTree(planner.graph, backup=backup, rollout_hook=hook,  # the hook's Generator, as the planner's
                      rollout_rng=np.random.default_rng(uniforms.rng.bit_generator.seed_seq.spawn(1)[0]))

    def compare(node, result):
        root = planner.graph.node_id(node)
        search(tree, root, samples, uniforms)
        assert same_stream_position(planner.uniforms, uniforms)
        visited = np.flatnonzero(planner.visits[: planner.graph.n_nodes] > 0)
        in_tree = visited[planner.graph.outcome[visited] == Outcome.OPEN]
        assert sorted(tree.nodes) == in_tree.tolist()  # the same tree
        for g in in_tree:
            count, q_value = tree.statistics(g)
            assert planner.visits[g] == tree.visits[g]
            assert planner.count[g].tolist() == count.tolist()
            tried = count > 0
            np.testing.assert_allclose(planner.total[g][tried] / count[tried], q_value[tried], rtol=0,
                                       atol=VALUE_TOLERANCE)
        count, q_value = tree.statistics(root)
        assert result.stats["action_visits"] == [int(c) if ok else None for c, ok in
                                                 zip(count, planner.graph.first_edge[root] != UNAVAILABLE)]
        assert result.stats["action_values"] == [float(q) if c else None for q, c in zip(q_value, count)]

    assert play(problem, planner, seed, compare) >= 1


# ---------------------------------------------------------------------- both against mu*
@pytest.mark.slow
def test_reference_and_kernel_cb_ams_estimate_mu_star(medical, medical_exact):
    """The max estimator at N_i = 300: over 10 seeds its estimates have mean mu* + 0.009 (the
    bias of a maximum over noisy means, docs/planners.md) and standard deviation 0.014, so the
    mean of 3 seeds lies within 0.009 + 3 * 0.014 / sqrt(3) = 0.033 of mu*.  The paper's average
    (line 21) at N_i = 100 sits 0.11 below mu* (sd 0.01): it stays more than 0.05 below."""
    estimates = []
    for seed in range(3):
        planner = CBAMSPlanner(medical, samples=300, seed=seed)
        kernel = planner.plan(medical.root()).value
        reference = cb_ams(planner.graph, planner.graph.node_id(medical.root()), 300, Memo(), UniformStream(seed))
        assert kernel == pytest.approx(reference, abs=VALUE_TOLERANCE)
        estimates.append(reference)
    assert abs(np.mean(estimates) - medical_exact.value) < 0.033
    planner = CBAMSPlanner(medical, samples=100, seed=0, estimator="paper")
    paper = cb_ams(planner.graph, planner.graph.node_id(medical.root()), 100, Memo(), UniformStream(0),
                   estimator="paper")
    assert planner.plan(medical.root()).value == pytest.approx(paper, abs=VALUE_TOLERANCE)
    assert paper < medical_exact.value - 0.05


def test_reference_and_kernel_mcts_reach_mu_star(medical, medical_exact):
    """With the partial Bellman backup, 3000 simulations cover the part of the medical unfolding
    that decides the root's value: both give ``mu*`` (to round-off) and ``mu*``'s action.  The
    running mean of returns (fix 1 of Algorithm 3) averages in the random rollouts and stays below."""
    for backup in ("bellman", "mean"):
        planner = MCTSPlanner(medical, samples=3000, seed=2, backup=backup)
        result = planner.plan(medical.root())
        tree = SearchTree(planner.graph, backup=backup)
        root = planner.graph.node_id(medical.root())
        search(tree, root, 3000, UniformStream(2))
        count, q_value = tree.statistics(root)
        reference = q_value[count > 0].max()
        assert result.value == pytest.approx(reference, abs=VALUE_TOLERANCE)
        if backup == "bellman":
            assert abs(reference - medical_exact.value) < 1e-9
            assert int(np.argmax(np.where(count > 0, q_value, -1))) == result.action == medical_exact.action
        else:
            assert reference < medical_exact.value - 0.02
