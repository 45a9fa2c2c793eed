"""The exact solver (Algorithm 1 + the DP of Section 4.1) against the paper and independent references.

* Fig. 4 of the paper (one-step unfolding of the medical example);
* the semantics of ``docs/semantics.md``, each pinned by a hand-made model with a value
  computed by hand (and cross-checked with the stormpy tree reference);
* node merging, against exact rational arithmetic (:mod:`fractions`);
* ``P_max`` at every tree node and the optimality of ``policy_action``, against
  :mod:`reference_stormpy` on the medical example and on random models;
* a Monte Carlo run of the optimal policy against true models drawn from the prior.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from random_models import random_problem
from reference_stormpy import OPEN, dense_transitions, export_layers, reference_values, stormpy_pmax

from activeclass_ros.core.episode import ModelWorld, Step, play_episode
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.expansion_kernel import merge_layer
from activeclass_ros.core.merge_index_kernel import HashedMergeIndex
from activeclass_ros.core.explicit_problem import ExplicitProblem
from activeclass_ros.core.model import THRESHOLD_TOLERANCE
from activeclass_ros.core.model_file import parse_model_text
from activeclass_ros.core.node_merge import MERGE_RESOLUTION, MergeIndex, grid_cells, merge_labels
from activeclass_ros.core.planner import ExactPlanner
from activeclass_ros.core.reference_exact import solve_plain
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.core.problem import Node
from activeclass_ros.domains.scenarios import load_problem

#: The thresholds (lambda_1, lambda_2) of Fig. 5 of the paper.
LAMBDAS = {"a": (0.8, 0.7), "b": (0.9, 0.8), "c": (0.95, 0.9)}
#: Random models of the agreement tests: every third has C = C1 x C2, every fourth observations.
RANDOM_SEEDS = range(30)
AGREEMENT = 1e-9
NODES_CHECKED = 3000


def medical(horizon: int = 6, lam: str = "a", safe: bool = True, **changes) -> ExplicitProblem:
    """The paper's medical example (Section 5.1) with thresholds ``lambda_lam`` and D = 10."""
    first, second = LAMBDAS[lam]
    overrides = {"horizon": horizon, "thresholds.1": first, "thresholds.2": second, **changes}
    if not safe:
        overrides["unsafe_states"] = []
    return load_problem("medical", overrides)


def random_case(seed: int) -> ExplicitProblem:
    return random_problem(seed, multi_attribute=seed % 3 == 1, observations=seed % 4 == 2)


def from_yaml(text: str, **task_changes) -> ExplicitProblem:
    model, task = parse_model_text(text)
    return ExplicitProblem(model, task.replace(**task_changes))


def assert_matches_reference(problem: ExplicitProblem) -> float:
    """``mu*`` of the exact solver equals the stormpy tree reference at every reachable node.

    Also checks ``policy_action``: at each open tree node it returns the node's value and an
    action whose stormpy Q-value attains it (at most :data:`NODES_CHECKED` nodes, sampled).
    Returns the root value.
    """
    solution = solve_exact(problem)
    tree, values = reference_values(problem.model, problem.task)
    assert solution.value == pytest.approx(values[0], abs=AGREEMENT)
    q_tree = tree.q_values(values)
    choice_key = tree.choice_node * problem.n_actions + tree.choice_action
    checked = np.arange(len(tree))
    if len(tree) > NODES_CHECKED:  # big trees: a seeded sample of the nodes
        checked = np.random.default_rng(len(tree)).choice(len(tree), NODES_CHECKED, replace=False)
    for k in checked:
        node = Node(int(tree.state[k]), tree.belief[k], float(tree.cost[k]), int(tree.depth[k]))
        found = solution.policy_action(node)
        assert found is not None, f"tree node {k} is missing from the unfolding"
        action, value = found
        assert value == pytest.approx(values[k], abs=AGREEMENT)
        if action >= 0:
            choice = np.searchsorted(choice_key, k * problem.n_actions + action)
            assert choice_key[choice] == k * problem.n_actions + action, "mu* picked an unavailable action"
            assert q_tree[choice] == pytest.approx(values[k], abs=AGREEMENT)
        else:
            assert tree.status[k] != OPEN or not np.any(tree.choice_node == k)
    return solution.value


# ------------------------------------------------------------------------- Fig. 4 of the paper
FIG4 = [  # (action, probability, next state, belief, cost, goal?) of q1..q6
    ("a1", 0.7, "s1", (4 / 7, 3 / 7), 2, False),
    ("a1", 0.3, "s2", (1 / 3, 2 / 3), 2, False),
    ("a2", 0.75, "s1", (0.4, 0.6), 5, False),
    ("a2", 0.25, "s2", (0.8, 0.2), 5, True),
    ("a3", 0.4, "s1", (0.625, 0.375), 0, False),
    ("a3", 0.6, "s2", (5 / 12, 7 / 12), 0, False),
]


def test_one_step_unfolding_is_fig4():
    problem = medical(horizon=1)
    solution = solve_exact(problem)
    root, first = solution.layers
    assert len(first) == 6 and len(root.edge_prob) == 6
    got = {(problem.action_names[a], problem.state_name(int(first.states[c]))): (p, c)
           for a, p, c in zip(root.edge_action, root.edge_prob, root.edge_child)}
    for action, prob, state, belief, cost, goal in FIG4:
        p, child = got[action, state]
        assert p == pytest.approx(prob, abs=1e-12)
        np.testing.assert_allclose(first.beliefs[child], belief, atol=1e-12)
        assert first.costs[child] == cost
        assert first.outcome[child] == (Outcome.CLASSIFIED if goal else Outcome.HORIZON_REACHED)  # H = 1
    # Only a2 can classify in one step: P_max = 0.25 (q4, which lands exactly on lambda_1 = 0.8)
    assert solution.value == pytest.approx(0.25, abs=1e-12)
    assert problem.action_names[solution.action] == "a2"


def test_goal_node_q4_is_not_expanded():
    solution = solve_exact(medical(horizon=2))
    first = solution.layers[1]
    q4 = np.flatnonzero(first.outcome == Outcome.CLASSIFIED)
    assert len(q4) == 1
    expanded = np.unique(first.edge_parent)
    assert q4[0] not in expanded and len(expanded) == 5


# ------------------------------------------------------------------------- semantics (docs/semantics.md)
FORK = """
name: fork
states: [start, left, right, one, two]
actions: [go, look]
initial_state: start
costs: {start: {go: 1, look: 1}, left: {go: 1, look: 1}, right: {go: 1, look: 1},
        one: {go: 1, look: 1}, two: {go: 1, look: 1}}
attributes: [class]
models:
  - name: m1
    prior: 0.5
    attributes: {class: "1"}
    transitions:
      go: {start: {left: 0.5, right: 0.5}, left: {left: 1}, right: {right: 1}, one: {one: 1}, two: {two: 1}}
      look: {start: {start: 1}, left: {left: 1}, right: {one: 1}, one: {one: 1}, two: {two: 1}}
  - name: m2
    prior: 0.5
    attributes: {class: "2"}
    transitions:
      go: {start: {left: 0.5, right: 0.5}, left: {left: 1}, right: {right: 1}, one: {one: 1}, two: {two: 1}}
      look: {start: {start: 1}, left: {left: 1}, right: {two: 1}, one: {one: 1}, two: {two: 1}}
task: {attribute: class, thresholds: {"1": 0.9, "2": 0.9}, horizon: 2}
"""


def test_state_is_part_of_the_node():
    """'go' splits into left/right with the same belief and cost; only 'right' can classify."""
    problem = from_yaml(FORK)
    solution = solve_exact(problem)
    first = solution.layers[1]
    at_left_or_right = np.isin(first.states, [1, 2])
    assert at_left_or_right.sum() == 2
    np.testing.assert_array_equal(first.beliefs[at_left_or_right], [[0.5, 0.5], [0.5, 0.5]])
    assert solution.value == pytest.approx(0.5, abs=1e-12)  # P(right) * P(look classifies) = 0.5 * 1
    assert assert_matches_reference(problem) == pytest.approx(0.5, abs=1e-12)


TRAP = """
name: trap
states: [start, trap, exit]
actions: [go]
initial_state: start
costs: {start: {go: 0}, trap: {go: 0}, exit: {go: 0}}
attributes: [class]
models:
  - {name: m1, prior: 0.5, attributes: {class: "1"},
     transitions: {go: {start: {trap: 1}, trap: {trap: 1}, exit: {exit: 1}}}}
  - {name: m2, prior: 0.5, attributes: {class: "2"},
     transitions: {go: {start: {exit: 1}, trap: {trap: 1}, exit: {exit: 1}}}}
task: {attribute: class, thresholds: {"1": 0.8, "2": 0.8}, unsafe_states: [trap], horizon: 1}
"""


def test_safety_is_checked_before_the_goal():
    """Model m1 ends in the unsafe state 'trap' with belief (1, 0): unsafe, not a goal."""
    problem = from_yaml(TRAP)
    trap = Node(1, np.array([1.0, 0.0]), 0.0, 1)
    assert problem.outcome(trap) == Outcome.UNSAFE
    assert solve_exact(problem).value == pytest.approx(0.5, abs=1e-12)
    assert solve_exact(problem.with_task(unsafe_states=frozenset())).value == pytest.approx(1.0, abs=1e-12)
    assert assert_matches_reference(problem) == pytest.approx(0.5, abs=1e-12)


def test_belief_bound_violation_is_checked_before_the_goal():
    """B_safe as a belief bound: a belief of class 1 above 0.95 is unsafe, however certain."""
    problem = from_yaml(TRAP.replace("unsafe_states: [trap]",
                                     "belief_bounds: [{attribute: class, value: '1', max: 0.95}]"))
    assert problem.outcome(Node(1, np.array([1.0, 0.0]), 0.0, 1)) == Outcome.UNSAFE
    assert problem.outcome(Node(2, np.array([0.0, 1.0]), 0.0, 1)) == Outcome.CLASSIFIED
    assert assert_matches_reference(problem) == pytest.approx(0.5, abs=1e-12)


def test_goal_test_is_non_strict_within_the_tolerance():
    """q4 of Fig. 4 has b(1) = 0.8 = lambda_1: a goal; a threshold 1e-9 higher is not met."""
    assert solve_exact(medical(horizon=1)).value == pytest.approx(0.25, abs=1e-12)
    forgiven = medical(horizon=1, **{"thresholds.1": 0.8 + THRESHOLD_TOLERANCE / 10})
    assert solve_exact(forgiven).value == pytest.approx(0.25, abs=1e-12)
    assert solve_exact(medical(horizon=1, **{"thresholds.1": 0.8 + 1e-9})).value == 0.0


CHAIN = """
name: chain
states: [c0, c1, c2, one, two]
actions: [wait, test]
initial_state: c0
costs: {c0: {wait: 0.1, test: 0.1}, c1: {wait: 0.1, test: 0.1}, c2: {wait: 0.1, test: 0.1},
        one: {wait: 0.1, test: 0.1}, two: {wait: 0.1, test: 0.1}}
attributes: [class]
models:
  - name: m1
    prior: 0.5
    attributes: {class: "1"}
    transitions:
      wait: {c0: {c1: 1}, c1: {c2: 1}, c2: {c2: 1}, one: {one: 1}, two: {two: 1}}
      test: {c0: {c0: 1}, c1: {c1: 1}, c2: {one: 1}, one: {one: 1}, two: {two: 1}}
  - name: m2
    prior: 0.5
    attributes: {class: "2"}
    transitions:
      wait: {c0: {c1: 1}, c1: {c2: 1}, c2: {c2: 1}, one: {one: 1}, two: {two: 1}}
      test: {c0: {c0: 1}, c1: {c1: 1}, c2: {two: 1}, one: {one: 1}, two: {two: 1}}
task: {attribute: class, thresholds: {"1": 0.9, "2": 0.9}, horizon: 3, cost_bound: 0.3}
"""


def test_horizon_counts_actions():
    """Classifying takes wait, wait, test: three actions."""
    problem = from_yaml(CHAIN)
    solution = solve_exact(problem)
    assert solution.value == 1.0
    assert len(solution.layers) == 4  # layers 0..H: the nodes after 0, 1, 2, 3 actions
    assert solve_exact(problem.with_task(horizon=2)).value == 0.0


def test_cost_bound_is_inclusive_and_forgives_round_off():
    """0.1 + 0.1 + 0.1 = 0.30000000000000004 in floating point, yet e + C <= D = 0.3 holds."""
    problem = from_yaml(CHAIN)
    assert 0.1 + 0.1 + 0.1 > 0.3
    assert solve_exact(problem).value == 1.0
    assert solve_exact(problem.with_task(cost_bound=0.29)).value == 0.0
    # the paper's a2 costs exactly C(s1, a2) = 5: available at D = 5, not at D = 4.9
    assert solve_exact(medical(horizon=1, cost_bound=5)).value == pytest.approx(0.25, abs=1e-12)
    assert solve_exact(medical(horizon=1, cost_bound=4.9)).value == 0.0


def test_open_node_without_affordable_action_has_value_zero():
    problem = from_yaml(CHAIN).with_task(cost_bound=0.25)
    solution = solve_exact(problem)
    assert solution.value == 0.0
    stuck = Node(2, np.array([0.5, 0.5]), 0.2, 2)  # at c2, every action would cost 0.3 > 0.25
    assert problem.outcome(stuck) == Outcome.COST_EXHAUSTED
    assert len(problem.available_actions(stuck)) == 0
    assert solution.policy_action(stuck) == (-1, 0.0)
    result = ExactPlanner(problem).plan(stuck)
    assert result.action is None and result.value == 0.0 and "cost" in result.reason
    assert_matches_reference(problem)


def test_initial_node_is_classified_like_any_other():
    sure = TRAP.replace("prior: 0.5, attributes: {class: \"1\"}", "prior: 0.9, attributes: {class: \"1\"}") \
               .replace("prior: 0.5, attributes: {class: \"2\"}", "prior: 0.1, attributes: {class: \"2\"}")
    goal_root = from_yaml(sure)
    solution = solve_exact(goal_root)
    assert (solution.value, solution.action, solution.n_nodes) == (1.0, -1, 1)
    assert solve_exact(goal_root.with_task(horizon=0)).value == 1.0
    assert ExactPlanner(goal_root).plan(goal_root.root()).action is None
    unsafe_root = goal_root.with_task(unsafe_states=frozenset({"start"}))
    assert solve_exact(unsafe_root).value == 0.0  # safety first, at the root too
    assert solve_exact(from_yaml(TRAP, horizon=0)).value == 0.0  # open root, no step: 0
    for problem in (goal_root, unsafe_root, from_yaml(TRAP, horizon=0)):
        assert_matches_reference(problem)


# ------------------------------------------------------------------------- node merging
COMMUTE = """
name: commute
states: [s0, s1]
actions: [a, b]
initial_state: s0
costs: {s0: {a: 1, b: 2}, s1: {a: 1, b: 2}}
attributes: [class]
models:
  - name: m1
    prior: 0.5
    attributes: {class: "1"}
    transitions:
      a: [[0.1, 0.9], [0.1, 0.9]]
      b: [[0.1, 0.9], [0.1, 0.9]]
  - name: m2
    prior: 0.5
    attributes: {class: "2"}
    transitions:
      a: [[0.2, 0.8], [0.2, 0.8]]
      b: [[0.35, 0.65], [0.35, 0.65]]
task: {attribute: class, thresholds: {"1": 0.99, "2": 0.99}, horizon: 2}
"""


def test_commuting_paths_merge_despite_round_off():
    """(a then b) and (b then a) both reach s0 with cost 3 and the same posterior (eq. (2) commutes)."""
    problem = from_yaml(COMMUTE)
    root = problem.root()
    paths = []
    for first, second in ((0, 1), (1, 0)):
        b = problem.update_belief(0, root.belief, first, 0, -1)
        paths.append(problem.update_belief(0, b, second, 0, -1))
    assert not np.array_equal(*paths), "premise: the two paths differ by round-off"
    second = solve_exact(problem).layers[2]
    hits = (second.states == 0) & (second.costs == 3) & np.all(np.abs(second.beliefs - paths[0]) < 1e-12, axis=1)
    assert hits.sum() == 1
    assert second.beliefs.shape[0] == exact_layer_sizes(problem)[2]


def test_nearly_equal_beliefs_stay_apart():
    """Likelihoods 0.1 and 0.1000001 of m1 give posteriors 2.2e-7 apart: two nodes, not one."""
    near = (COMMUTE.replace("b: 2}", "b: 1}")
            .replace("b: [[0.1, 0.9], [0.1, 0.9]]", "b: [[0.1000001, 0.8999999], [0.1000001, 0.8999999]]")
            .replace("b: [[0.35, 0.65], [0.35, 0.65]]", "b: [[0.2, 0.8], [0.2, 0.8]]"))
    first = solve_exact(from_yaml(near)).layers[1]
    at_s0 = first.beliefs[first.states == 0]
    assert len(at_s0) == 2
    assert 100 * MERGE_RESOLUTION < abs(at_s0[0, 0] - at_s0[1, 0]) < 1e-6


def test_merge_labels_guarantees():
    """Nodes within delta/(d+1) merge even across a grid boundary; nodes > delta apart never do."""
    delta = MERGE_RESOLUTION
    boundary = 123456 * delta
    below, above = boundary - 1e-4 * delta, boundary + 1e-4 * delta
    assert np.floor(below / delta) != np.floor(above / delta), "premise: the pair straddles a cell boundary"
    beliefs = np.array([[below, 1 - below], [above, 1 - above], [below + 2 * delta, 1 - below - 2 * delta],
                        [below, 1 - below], [below, 1 - below]])
    states = np.array([0, 0, 0, 1, 0])
    costs = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    inverse, first = merge_labels(states, costs, beliefs)
    assert inverse[0] == inverse[1]  # round-off apart, straddling grid 0: merged by another grid
    assert len(set(inverse.tolist())) == 4  # 2 delta apart / other state / other cost: separate
    np.testing.assert_array_equal(first, [0, 2, 3, 4])


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_hashed_merge_is_merge_labels(threads, monkeypatch):
    """The compiled hash merge gives merge_labels' groups, representatives and numbering, also for
    chains of nodes each within delta of the next and for pairs that straddle cell boundaries,
    with the buckets merged by one thread or split between several."""
    from activeclass_ros.core import expansion_kernel

    monkeypatch.setattr(expansion_kernel, "MERGE_THREADS", threads)
    monkeypatch.setattr(expansion_kernel, "THREADED_MERGE_MIN", 0)
    monkeypatch.setattr(expansion_kernel, "_POOL", [])
    rng = np.random.default_rng(7)
    delta = MERGE_RESOLUTION
    centres = rng.integers(0, 50, size=(400, 2)) * 3 * delta + 1e-3  # some cells, shared by many nodes
    coords = centres[rng.integers(0, len(centres), 3000)] + rng.uniform(-1.5, 1.5, size=(3000, 2)) * delta
    states = rng.integers(0, 3, 3000)
    beliefs = np.column_stack([coords[:, 1], 1 - coords[:, 1]])
    expected = merge_labels(states, coords[:, 0], beliefs)
    assert 100 < len(expected[1]) < 2500, "premise: many groups, many merged"
    got = merge_layer(states[:, None].astype(np.int64), coords[:, 0].copy(), beliefs)
    for want, have in zip(expected, got):
        np.testing.assert_array_equal(have, want)


def test_hashed_merge_index_is_merge_index():
    """The belief graph's compiled index gives MergeIndex's ids batch after batch (tables grown
    from 16 slots on the way), with merges within a batch, across batches and across grids."""
    rng = np.random.default_rng(3)
    delta = MERGE_RESOLUTION
    centres = rng.integers(0, 100, size=(300, 2)) * 3 * delta + 1e-3
    reference, hashed = MergeIndex(), HashedMergeIndex(capacity=16)
    nodes = merged = 0
    for _ in range(40):
        m = int(rng.integers(1, 200))
        coords = centres[rng.integers(0, len(centres), m)] + rng.uniform(-1.5, 1.5, size=(m, 2)) * delta
        exact = np.column_stack([rng.integers(0, 3, m), rng.integers(0, 2, m)])
        beliefs = np.column_stack([coords[:, 1], 1 - coords[:, 1]])
        want = reference.ids(grid_cells(exact, coords[:, 0], beliefs), nodes)
        got = hashed.ids(exact, coords[:, 0], beliefs, nodes)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1]
        nodes += len(want[1])
        merged += m - len(want[1])
    assert nodes > 500 and merged > 300, "premise: many nodes, many merges"


LAYER_FIELDS = ("states", "beliefs", "costs", "outcome", "edge_parent", "edge_action", "edge_prob", "edge_child",
                "value", "q_values", "best_action")


def assert_same_layers(problem) -> None:
    compiled, reference = solve_exact(problem), solve_exact(problem, compiled=False)
    assert compiled.nodes_per_layer == reference.nodes_per_layer
    for fast, slow in zip(compiled.layers, reference.layers):
        for name in LAYER_FIELDS:
            np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name), err_msg=name)


@pytest.mark.parametrize("safe", [True, False])
@pytest.mark.parametrize("lam", ["a", "c"])
def test_compiled_unfolding_is_the_reference_bit_for_bit_medical(lam, safe):
    problem = medical(horizon=12, lam=lam, safe=safe)
    assert solve_exact(problem).n_nodes > 5000, "premise: a deep unfolding"
    assert_same_layers(problem)


@pytest.mark.parametrize("seed", list(RANDOM_SEEDS)[:12])
def test_compiled_unfolding_is_the_reference_bit_for_bit_random(seed):
    """Random models: with and without observations, one and two attributes, cost bounds."""
    assert_same_layers(random_case(seed))


def test_compiled_unfolding_is_the_reference_bit_for_bit_intruder():
    assert_same_layers(load_problem("intruder", {"horizon": 5}))


@pytest.mark.parametrize("case", ["medical", *[f"random:{seed}" for seed in range(8)]])
def test_plain_python_reference_is_the_compiled_solver_bit_for_bit(case):
    """core/reference_exact.py, node by node in plain Python: the same layers and the same value."""
    problem = medical(horizon=8, lam="c") if case == "medical" else random_case(int(case.split(":")[1]))
    value, layers = solve_plain(problem)
    solution = solve_exact(problem)
    assert value == solution.value
    assert [len(layer) for layer in layers] == solution.nodes_per_layer
    for plain, layer in zip(layers, solution.layers):
        np.testing.assert_array_equal([s for s, _, _ in plain], layer.states)
        np.testing.assert_array_equal([b for _, b, _ in plain], layer.beliefs)
        np.testing.assert_array_equal([e for _, _, e in plain], layer.costs)


def exact_layer_sizes(problem: ExplicitProblem) -> list[int]:
    """Distinct nodes ``(s, b, e)`` per layer in exact rational arithmetic (decimal inputs).

    Every number of the model is read as the decimal its float prints as, so equal beliefs
    are equal and different ones differ: the ground truth the merging must reproduce.
    """
    model, task = problem.model, problem.task
    exact = np.vectorize(lambda x: Fraction(repr(float(x))), otypes=[object])
    transitions = exact(dense_transitions(model))  # (M, A, S, S)
    costs = exact(model.costs)
    bound = None if np.isinf(task.cost_bound) else Fraction(repr(task.cost_bound))
    unsafe = {model.state_index[s] for s in task.unsafe_states}
    goals = [([v[task.attribute] == value for v in model.model_values], Fraction(repr(threshold)))
             for value, threshold in task.thresholds.items()]
    assert model.observation_prob is None and not task.belief_bounds, "helper covers the plain case"

    def is_open(node) -> bool:
        state, belief, _ = node
        return state not in unsafe and not any(sum(b for b, m in zip(belief, members) if m) >= threshold
                                               for members, threshold in goals)

    layer = {(model.initial_state, tuple(exact(model.priors)), Fraction(0))}
    sizes = [len(layer)]
    for _ in range(task.horizon):
        following = set()
        for state, belief, cost in filter(is_open, layer):
            for a in range(model.n_actions):
                new_cost = cost + costs[state, a]
                if bound is not None and new_cost > bound:
                    continue
                for s_next in range(model.n_states):
                    joint = [b * transitions[i, a, state, s_next] for i, b in enumerate(belief)]
                    total = sum(joint)
                    if total > 0:
                        following.add((s_next, tuple(j / total for j in joint), new_cost))
        if not following:
            break
        layer = following
        sizes.append(len(layer))
    return sizes


@pytest.mark.parametrize("safe", [True, False])
@pytest.mark.parametrize("lam", ["a", "c"])
def test_medical_layers_have_exactly_the_distinct_nodes(lam, safe):
    problem = medical(horizon=6, lam=lam, safe=safe)
    assert solve_exact(problem).nodes_per_layer == exact_layer_sizes(problem)


@pytest.mark.parametrize("seed", [s for s in RANDOM_SEEDS if s % 3 != 1 and s % 4 != 2][:8])
def test_random_layers_have_exactly_the_distinct_nodes(seed):
    problem = random_case(seed)
    assert solve_exact(problem).nodes_per_layer == exact_layer_sizes(problem)


# ------------------------------------------------------------------------- agreement with stormpy
@pytest.mark.parametrize("safe", [True, False])
@pytest.mark.parametrize("lam", sorted(LAMBDAS))
@pytest.mark.parametrize("horizon", range(1, 7))
def test_medical_agrees_with_stormpy(horizon, lam, safe):
    assert_matches_reference(medical(horizon, lam, safe))


def test_medical_paper_value():
    """H = 6, lambda_a, B_safe = {s != s3}, D = 10: the value quoted for the paper's example."""
    assert solve_exact(medical()).value == pytest.approx(0.7588255, abs=1e-12)


@pytest.mark.parametrize("seed", RANDOM_SEEDS)
def test_random_model_agrees_with_stormpy(seed):
    assert_matches_reference(random_case(seed))


def test_random_models_are_not_trivial():
    """The agreement above means something: many values are strictly between 0 and 1."""
    values = [solve_exact(random_case(seed)).value for seed in RANDOM_SEEDS]
    interior = [v for v in values if 0.0 < v < 1.0]
    assert len(interior) >= len(values) // 2
    kinds = [random_case(seed) for seed in RANDOM_SEEDS]
    assert sum(len(p.model.attributes) == 2 for p in kinds) >= 8
    assert sum(p.model.observation_prob is not None for p in kinds) >= 6
    assert sum(bool(p.task.belief_bounds) for p in kinds) >= 3


@pytest.mark.parametrize("lam", sorted(LAMBDAS))
def test_stormpy_on_our_unfolding_agrees_with_our_dp(lam):
    """The DP of Section 4.1 on our merged unfolding, redone by stormpy on the same graph."""
    for safe in (True, False):
        problem = medical(horizon=8, lam=lam, safe=safe)
        solution = solve_exact(problem)
        values = stormpy_pmax(export_layers(solution.layers, problem.n_actions), problem.horizon)
        np.testing.assert_allclose(values, np.concatenate([layer.value for layer in solution.layers]),
                                   atol=AGREEMENT)


# ------------------------------------------------------------------------- Monte Carlo
def success_frequency(problem: ExplicitProblem, episodes: int, seed: int) -> float:
    """Run ``mu*`` against true models drawn from the prior; the fraction of classified episodes.

    The one episode loop (:func:`play_episode`): each step takes the exact planner's action at
    the reached node, draws ``(s', z)`` from the true model (``sample_world``) and applies
    eq. (2) (``update_belief``).
    """
    rng = np.random.default_rng(seed)
    planner = ExactPlanner(problem)

    def in_the_unfolding(step: Step) -> None:
        assert step.node.step == 0 or not step.result.stats["resolved"], "a node reached online is not unfolded"

    episodes_run = (play_episode(problem, planner, ModelWorld(problem, rng), on_step=in_the_unfolding)
                    for _ in range(episodes))
    return sum(e.classified for e in episodes_run) / episodes


@pytest.mark.slow  # 20000 simulated episodes each: ~10 s on a quiet core
@pytest.mark.parametrize("problem_of", [lambda: medical(), lambda: random_case(18)], ids=["medical", "observations"])
def test_optimal_policy_succeeds_with_frequency_mu_star(problem_of):
    problem = problem_of()
    mu = solve_exact(problem).value
    assert 0.05 < mu < 0.95, "premise: a frequency test needs a value away from 0 and 1"
    episodes = 20000
    sigma = np.sqrt(mu * (1 - mu) / episodes)
    assert abs(success_frequency(problem, episodes, seed=7) - mu) < 3 * sigma
