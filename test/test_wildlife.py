"""Wildlife classification (Section 5.3): motion, detection model, belief MDP, simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from activeclass_ros.core.episode import ModelWorld, play_episode
from activeclass_ros.core.model import ModelError, Task
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.core.problem import Node
from activeclass_ros.domains.env import ClassificationEnv
from activeclass_ros.domains.grid import Grid, line_of_sight
from activeclass_ros.domains.wildlife import DetectionModel, WildlifeLayout, WildlifeProblem
from activeclass_ros.domains.scenarios import load_problem
from activeclass_ros.core.solvers import PlannerSettings, make_planner

JOINT = ("kangaroo+kangaroo", "kangaroo+other", "other+kangaroo", "other+other")


def paper_accuracy(d: float, line_of_sight: bool = True) -> float:
    """Section 5.3, written out independently of the implementation."""
    if not line_of_sight:
        return 0.5
    return 0.95 if d == 0 else max(0.95 - math.exp(-4.0 / d), 0.5)


def hand_made(obstacles=(), uav=(2, 2), animals=((2, 4), (5, 2)), axes=(1, 0), headings=(0, 0), size=8):
    blocked = np.zeros((size, size), dtype=bool)
    for cell in obstacles:
        blocked[cell] = True
    layout = WildlifeLayout(Grid(blocked), uav, animals, axes, headings)
    task = Task(attribute="joint", thresholds={v: 0.9 for v in JOINT}, horizon=10)
    return WildlifeProblem(layout, DetectionModel(), task)


def test_accuracy_formula():
    model = DetectionModel()
    distances = np.array([0.0, 0.5, 1.0, math.sqrt(2), 2.0, 3.0, 4.0, 5.0, 5.01, 7.0, 100.0])
    np.testing.assert_allclose(model.accuracy(distances), [paper_accuracy(d) for d in distances])
    assert model.radius == pytest.approx(4.0 / math.log(1 / 0.45))
    assert model.accuracy(model.radius + 1e-9) == 0.5 < model.accuracy(model.radius - 1e-3)


def test_observation_probabilities_match_the_formula():
    problem = hand_made(obstacles=[(4, 2)])  # blocks the UAV's view of animal 2 at (5, 2)
    state = problem.initial_state
    like = problem.observation_likelihood(np.array([state]))[0]  # (models, observations)
    p1 = paper_accuracy(2.0)  # animal 1 two cells east, clear view
    p2 = paper_accuracy(3.0, line_of_sight=False)
    for m, (t1, t2) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
        for z, (o1, o2) in enumerate([(0, 0), (0, 1), (1, 0), (1, 1)]):
            expected = (p1 if o1 == t1 else 1 - p1) * (p2 if o2 == t2 else 1 - p2)
            assert like[m, z] == pytest.approx(expected)
    np.testing.assert_allclose(like.sum(axis=1), 1.0)


def test_detection_distance_and_line_of_sight_in_the_observation():
    problem = hand_made(obstacles=[(4, 2)])
    uav_cell = problem.sensor_cell(problem.initial_state)
    first, second = problem.detections(problem.initial_state, 2)  # z = (other, kangaroo)
    assert (first.observed_type, second.observed_type) == ("other", "kangaroo")
    assert first.distance == pytest.approx(math.dist(uav_cell, first.cell)) and first.line_of_sight
    assert not second.line_of_sight


def test_accuracy_table_agrees_with_the_bresenham_line_of_sight():
    problem = load_problem("wildlife", {"grid_size": 30, "obstacle_density": 0.3, "seed": 4})
    grid = problem.layout.grid
    rng = np.random.default_rng(0)
    uav = rng.choice(grid.free_cells, 3000)
    near = np.clip(uav + rng.integers(-5, 6, 3000) * grid.n_cols + rng.integers(-5, 6, 3000), 0, grid.n_cells - 1)
    acc = problem.accuracies(uav, near)
    for u, a, got in zip(uav, near, acc):
        cu, ca = grid.cell(u), grid.cell(a)
        assert got == pytest.approx(paper_accuracy(math.dist(cu, ca), line_of_sight(grid, cu, ca)))


def test_animals_walk_back_and_forth_across_the_grid_over_obstacles():
    """Section 5.3: "back-and-forth across the gridworld" -- obstacles block the camera, not the animals."""
    problem = hand_made(obstacles=[(2, 6), (3, 2)], animals=((2, 4), (5, 2)), axes=(1, 0), headings=(0, 1))
    state, trail = problem.initial_state, []
    for _ in range(14):
        state = int(problem.next_states(np.array([state]), 0)[0])
        trail.append(problem.target_cells(state))
    first = [cells[0] for cells in trail]
    second = [cells[1] for cells in trail]
    # animal 1 heads east over the obstacle at (2, 6), turns at the east border, walks to the west one
    assert first == [(2, 5), (2, 6), (2, 7), (2, 6), (2, 5), (2, 4), (2, 3), (2, 2), (2, 1), (2, 0), (2, 1),
                     (2, 2), (2, 3), (2, 4)]
    # animal 2 heads north over the obstacle at (3, 2), turns at the top border
    assert second[:8] == [(4, 2), (3, 2), (2, 2), (1, 2), (0, 2), (1, 2), (2, 2), (3, 2)]


def test_closed_form_animal_cell_agrees_with_the_step_table():
    from activeclass_ros.domains.wildlife_kernels import _animal_cell_after

    problem = load_problem("wildlife", {"grid_size": 13, "obstacle_density": 0.3, "seed": 2})
    grid = problem.layout.grid
    for sub in range(0, 2 * problem.n_cells, 7):
        for j, axis in enumerate(problem.layout.animal_axes):
            walked = sub
            for k in range(40):
                assert _animal_cell_after(sub, axis, grid.n_rows, grid.n_cols, k) == walked // 2, (sub, axis, k)
                walked = int(problem._animal_next[j][walked])


def shadowing(size=30, seed=1, steps=60):
    """A heuristic episode's UAV and animal cells (``heuristic`` planner, true model 0, no obstacles)."""
    problem = load_problem("wildlife", {"grid_size": size, "seed": seed, "horizon": steps, "obstacle_density": 0.0})
    planner = make_planner(PlannerSettings("heuristic", seed=0), problem)
    world = ModelWorld(problem, np.random.default_rng(seed), true_model=0)
    trail = []
    play_episode(problem, planner, world, 0, on_step=lambda s: trail.append(
        (s.next_node, problem.sensor_cell(s.next_node.state), problem.target_cells(s.next_node.state))))
    return problem, trail


def test_default_policy_intercepts_an_animal_and_shadows_it():
    problem, trail = shadowing()
    gaps = [min(abs(uav[0] - a[0]) + abs(uav[1] - a[1]) for a in animals) for _, uav, animals in trail]
    start = problem.sensor_cell(problem.initial_state), problem.target_cells(problem.initial_state)
    assert min(abs(start[0][0] - a[0]) + abs(start[0][1] - a[1]) for a in start[1]) > 5  # starts out of range
    first = [abs(uav[0] - a[0]) + abs(uav[1] - a[1]) for _, uav, (a, _) in trail]
    second = [abs(uav[0] - b[0]) + abs(uav[1] - b[1]) for _, uav, (_, b) in trail]
    met = next(i for i, g in enumerate(gaps) if g <= 1)  # next to an animal, as early as possible:
    shadowed, j = (first, 0) if first[met] <= 1 else (second, 1)
    earliest = next(k for k, (_, _, cells) in enumerate(trail)
                    if abs(start[0][0] - cells[j][0]) + abs(start[0][1] - cells[j][1]) <= k + 2)
    assert met <= earliest + 1
    # it stays on or next to that animal until the animal is settled, and the episode classifies
    settled = next(i for i, (node, _, _) in enumerate(trail)
                   if max(node.belief[0] + node.belief[1], node.belief[0] + node.belief[2]) > 0.9)
    assert met <= settled and all(g <= 1 for g in shadowed[met:settled + 1])
    assert problem.outcome(trail[-1][0]) == Outcome.CLASSIFIED



def test_default_policy_moves_are_open_and_take_the_shorter_way_round_a_wall():
    wall = [(r, 4) for r in range(0, 7)]  # a wall with a gap at the bottom row
    problem = hand_made(obstacles=wall, uav=(1, 2), animals=((1, 6), (1, 6)), axes=(0, 0), headings=(0, 0))
    rng = np.random.default_rng(0)
    node, cells = problem.root(), []
    for _ in range(12):
        action = problem.default_action(node, rng)
        node = problem.sample_successor(node, action, rng)
        cells.append(problem.sensor_cell(node.state))
    assert all(a != b for a, b in zip([(1, 2)] + cells, cells))  # never a blocked move
    through = cells.index((7, 4))  # the gap: the only way east
    assert through <= 8 and all(c[1] < 4 for c in cells[:through]) and all(c[1] >= 4 for c in cells[through:])


def test_the_distance_field_cache_changes_no_move(monkeypatch):
    """Rollouts and default actions with the cache of distance fields equal those with a cache of
    one field (recomputed at every change of target), on an obstacle-rich large grid."""
    from activeclass_ros.domains import wildlife

    def draws(problem):
        rng = np.random.default_rng(3)
        node = problem.root()
        rolls = [problem.rollout(node, rng) for _ in range(40)]
        return rolls, [problem.default_action(problem.sample_successor(node, a % 4, rng), rng) for a in range(40)]

    overrides = {"grid_size": 60, "horizon": 60, "seed": 4}
    cached = load_problem("wildlife", overrides)
    assert cached._policy[5].shape[0] == wildlife.FIELD_CACHE_ROWS
    monkeypatch.setattr(wildlife, "FIELD_CACHE_ROWS", 1)
    single = load_problem("wildlife", overrides)
    assert single._policy[5].shape[0] == 1
    assert draws(cached) == draws(single)
    assert len(set(cached._policy[7])) > 1  # several targets' fields were kept


def test_heuristic_planner_needs_a_default_policy(medical):
    with pytest.raises(ValueError, match="no default policy"):
        make_planner(PlannerSettings("heuristic"), medical)


def test_uav_moves_and_blocked_moves_stay():
    problem = hand_made(obstacles=[(1, 2)], uav=(2, 0))
    state, cells = problem.initial_state, []
    for action in ("west", "north", "east", "east", "north"):
        state = int(problem.next_states(np.array([state]), problem.action_names.index(action))[0])
        cells.append(problem.sensor_cell(state))
    assert cells == [(2, 0), (1, 0), (1, 1), (1, 1), (0, 1)]  # the border, then the obstacle, block


def test_expansion_rows_sum_to_one_and_posteriors_follow_eq_2():
    problem = load_problem("wildlife", {"grid_size": 12, "seed": 3})
    rng = np.random.default_rng(1)
    nodes = [problem.root()]
    for _ in range(30):
        nodes.append(problem.sample_successor(nodes[-1], int(rng.integers(4)), rng))
    states = np.array([n.state for n in nodes])
    beliefs = np.array([n.belief for n in nodes])
    for action in range(4):
        succ = problem.expand(states, beliefs, action)
        np.testing.assert_allclose(np.bincount(succ.parent, weights=succ.prob), 1.0)
        for k in range(len(succ.prob)):
            parent = succ.parent[k]
            posterior = problem.update_belief(int(states[parent]), beliefs[parent], action,
                                              int(succ.next_state[k]), int(succ.observation[k]))
            np.testing.assert_allclose(succ.next_belief[k], posterior, atol=1e-12)


def test_merged_outcomes_when_an_animal_is_out_of_sight():
    problem = hand_made(animals=((2, 4), (7, 7)))  # animal 2 is far away: its reports are noise
    succ = problem.successors(problem.root(), 1)
    assert len(succ.prob) == 2 and set(succ.observation.tolist()) == {0, 2}  # animal 2 reported as kangaroo
    np.testing.assert_allclose(succ.prob.sum(), 1.0)
    full = problem.observation_likelihood(succ.next_state[:1])[0]  # (models, z), z = 2 o_1 + o_2
    marginal = (problem.priors[:, None] * full).sum(axis=0)
    np.testing.assert_allclose(sorted(succ.prob), sorted([marginal[0] + marginal[1], marginal[2] + marginal[3]]))


def test_compiled_rollout_matches_sampling_the_belief_mdp():
    """The rollout kernel (the default policy until G or H) has the success rate and mean
    length of the same loop written with :meth:`default_action`, :meth:`sample_successor` and
    the outcome rule of the base class."""
    problem = hand_made(animals=((2, 5), (6, 1)), axes=(0, 1))
    problem = WildlifeProblem(problem.layout, problem.detection, problem.task.replace(horizon=5))
    rng = np.random.default_rng(4)
    n = 2000
    compiled = [problem.rollout(problem.root(), rng) for _ in range(n)]
    wins, lengths = 0, []
    for _ in range(n):
        node = problem.root()
        while problem.outcome(node) == Outcome.OPEN:
            node = problem.sample_successor(node, problem.default_action(node, rng), rng)
        wins += problem.outcome(node) == Outcome.CLASSIFIED
        lengths.append(node.step)
    reference = wins / n
    assert 0.05 < reference < 0.95
    rate = sum(r for r, _ in compiled) / n
    assert abs(rate - reference) <= 4.5 * math.sqrt(2 * reference * (1 - reference) / n)
    assert abs(np.mean([k for _, k in compiled]) - np.mean(lengths)) <= 4.5 * np.std(lengths) * math.sqrt(2 / n)
    assert all((r == 0.0 and k == 5) or (r == 1.0 and 1 <= k <= 5) for r, k in compiled)  # failing: the horizon


@pytest.mark.parametrize("true_model", [0, 2])
def test_simulator_frequencies_match_the_observation_model(true_model):
    problem = hand_made()
    env = ClassificationEnv(problem, true_model=true_model)
    env.reset(seed=3)
    n = 5000
    counts = np.zeros(4)
    for _ in range(n):
        env.reset()
        obs, _ = env.step("east")
        counts[obs.observation] += 1
    expected = problem.observation_likelihood(np.array([obs.state]))[0, true_model]
    sigma = np.sqrt(expected * (1 - expected) / n)
    assert np.all(np.abs(counts / n - expected) <= 4.5 * sigma)
    assert obs.state == int(problem.next_states(np.array([problem.initial_state]), 1)[0])


def test_likelihood_is_zero_off_the_deterministic_successor():
    problem = hand_made()
    nxt = int(problem.next_states(np.array([problem.initial_state]), 0)[0])
    assert problem.likelihood(problem.initial_state, 1, nxt, 0).sum() == 0.0
    assert problem.likelihood(problem.initial_state, 0, nxt, 0).sum() > 0.0


def test_every_belief_is_safe_and_the_goal_is_a_joint_model_at_0_9():
    problem = load_problem("wildlife")
    states = np.full(3, problem.initial_state)
    beliefs = np.array([[0.25] * 4, [0.9, 0.05, 0.03, 0.02], [0.5, 0.4, 0.05, 0.05]])
    assert problem.outcomes(states, beliefs).tolist() == [Outcome.OPEN, Outcome.CLASSIFIED, Outcome.OPEN]
    assert math.isinf(problem.cost_bound)
    np.testing.assert_allclose(problem.priors, 0.25)


def test_per_animal_attribute():
    problem = load_problem("wildlife", {"attribute": "animal_1"})
    # b(animal_1 = kangaroo) = 0.5 + 0.4 = 0.9
    assert problem.outcomes(np.array([problem.initial_state]), np.array([[0.5, 0.4, 0.05, 0.05]]))[0] == Outcome.CLASSIFIED


def test_layouts_are_seeded_and_large_grids_work():
    a = load_problem("wildlife", {"grid_size": 100, "seed": 7})
    b = load_problem("wildlife", {"grid_size": 100, "seed": 7})
    c = load_problem("wildlife", {"grid_size": 100, "seed": 8})
    assert a.initial_state == b.initial_state != c.initial_state
    grid = a.layout.grid
    for cell in (a.sensor_cell(a.initial_state),) + a.target_cells(a.initial_state):
        assert grid.is_free(cell)  # every start is free
    node = a.root()
    rng = np.random.default_rng(0)
    for step in range(200):
        node = a.sample_successor(node, step % 4, rng)
        assert grid.is_free(a.sensor_cell(node.state))  # the UAV never enters an obstacle
        assert all(grid.contains(cell) for cell in a.target_cells(node.state))  # animals may walk over one


@pytest.mark.parametrize("overrides, message", [
    ({"grid_sise": 10}, "--set grid_sise: unknown key"),
    ({"grid_size": 1}, "wildlife.grid_size: 1 is outside"),
    ({"grid_size": 10.5}, "wildlife.grid_size: 10.5 is not an integer"),
    ({"obstacle_density": 1.2}, "wildlife.obstacle_density"),
    ({"attribute": "colour"}, "wildlife.attribute: 'colour' is not one of"),
    ({"threshold": 1.5}, "wildlife.threshold"),
    ({"max_accuracy": 0.4}, "wildlife.max_accuracy"),
])
def test_bad_configuration_is_one_clear_line(overrides, message):
    with pytest.raises(ModelError, match=message) as err:
        load_problem("wildlife", overrides)
    assert "\n" not in str(err.value)


def test_state_and_observation_names_round_trip():
    problem = load_problem("wildlife", {"grid_size": 20, "seed": 5})
    rng = np.random.default_rng(0)
    node = problem.root()
    for _ in range(40):
        node = problem.sample_successor(node, int(rng.integers(4)), rng)
        assert problem.state_from_name(problem.state_name(node.state)) == node.state
    assert [problem.observation_from_name(problem.observation_name(z)) for z in range(4)] == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="expected"):
        problem.state_from_name("uav=r1c1")
    with pytest.raises(ValueError, match="outside the grid"):
        problem.state_from_name("uav=r99c1 " + problem.state_name(node.state).split(" ", 1)[1])


def test_mcts_without_signal_follows_the_default_policy_and_else_breaks_ties_at_random():
    """Issue 12: on a 100 x 100 grid with a short horizon no rollout reaches G, every root value
    is 0, and the answer is the default policy's move (not the lowest index every time);
    without a default policy the tie goes to a seeded random action."""
    from activeclass_ros.core.mcts import MCTSPlanner

    problem = load_problem("wildlife", {"grid_size": 100, "horizon": 8, "seed": 0})
    root = problem.root()
    moves = {problem.default_action(root, np.random.default_rng(k)) for k in range(20)}
    answers = []
    for seed in range(6):
        result = MCTSPlanner(problem, samples=40, seed=seed).plan(root)
        assert result.value == 0.0 and set(result.stats["action_values"]) == {0.0}
        answers.append(result.action)
    assert set(answers) <= moves
    problem.default_action = None  # hides the default policy
    blind = [MCTSPlanner(problem, samples=40, seed=seed).plan(root).action for seed in range(12)]
    assert len(set(blind)) > 1
    assert blind == [MCTSPlanner(problem, samples=40, seed=seed).plan(root).action for seed in range(12)]


@pytest.mark.parametrize("outcome", [Outcome.CLASSIFIED, Outcome.HORIZON_REACHED])
def test_heuristic_planner_answers_terminal_nodes_and_is_seeded(outcome):
    problem = load_problem("wildlife", {"grid_size": 20, "seed": 2})
    root = problem.root()
    belief = np.array([0.95, 0.05, 0.0, 0.0]) if outcome == Outcome.CLASSIFIED else root.belief
    terminal = Node(root.state, belief, 0.0, 0 if outcome == Outcome.CLASSIFIED else problem.horizon)
    planner = make_planner(PlannerSettings("heuristic", seed=3), problem)
    assert planner.plan(terminal).action is None and planner.plan(terminal).outcome == outcome
    first = [make_planner(PlannerSettings("heuristic", seed=3), problem).plan(root).action for _ in range(3)]
    assert len(set(first)) == 1 and first[0] == problem.default_action(root, np.random.default_rng(3))
