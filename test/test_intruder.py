"""Intruder classification (Section 5.2): the HMMDP built from the map, gamma, the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from activeclass_ros.core.episode import ModelWorld, play_episode
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.model import ModelError
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.core.solvers import PlannerSettings, make_planner
from activeclass_ros.domains.env import ClassificationEnv
from activeclass_ros.domains.grid import MOVE_DELTAS, line_cells
from activeclass_ros.domains.scenarios import load_problem


def intruder(**overrides):
    return load_problem("intruder", overrides)


def next_cells(problem, state):
    """Cells reached by north, east, south, west from ``state`` (blocked: stay), from the map."""
    grid = problem.layout.grid
    r, c = problem.layout.state_cells[state]
    out = []
    for dr, dc in MOVE_DELTAS:
        there = (r + dr, c + dc)
        out.append(there if grid.is_free(there) else (r, c))
    return out


def row_of(problem, model, action, state):
    """``{cell: probability}`` of one transition row."""
    matrix = problem.model.transition_matrix(model, action)
    return {problem.layout.state_cells[t]: matrix[state, t] for t in np.flatnonzero(matrix[state])}


def bfs_distance(problem, cell, targets):
    grid = problem.layout.grid
    return grid.distances_to(np.array([grid.index(t) for t in targets]))[grid.index(cell)]


@pytest.mark.parametrize("gamma", [0.0, 0.1, 0.37, 1.0])
def test_transition_rows_sum_to_one(gamma):
    problem = intruder(gamma=gamma)
    for m in range(problem.n_models):
        for a in range(problem.n_actions):
            np.testing.assert_allclose(problem.model.transition_matrix(m, a).sum(axis=1), 1.0, atol=1e-12)


def test_gamma_one_is_uniform_over_moves_for_every_class_and_action():
    problem = intruder(gamma=1.0)
    for s in range(problem.model.n_states):
        expected: dict = {}
        for cell in next_cells(problem, s):
            expected[cell] = expected.get(cell, 0.0) + 0.25
        for m in range(2):
            for a in range(2):
                assert row_of(problem, m, a, s) == pytest.approx(expected)


def test_gamma_zero_human_walks_a_shortest_path():
    problem = intruder(gamma=0.0)
    layout = problem.layout
    human = problem.model_names.index("human")
    for action, targets in (("observe", layout.green), ("alarm", (layout.hiding,))):
        a = problem.action_names.index(action)
        for s, cell in enumerate(layout.state_cells):
            row = row_of(problem, human, a, s)
            here = bfs_distance(problem, cell, targets)
            if here == 0:
                assert row == {cell: 1.0}
                continue
            # every successor is one step closer, and the closer neighbours share the mass evenly
            closer = [c for c in set(next_cells(problem, s)) if bfs_distance(problem, c, targets) == here - 1]
            assert row == pytest.approx({c: 1.0 / len(closer) for c in closer})


def test_gamma_mixes_the_intended_move_with_uniform_noise():
    gamma = 0.2
    problem, exact = intruder(gamma=gamma), intruder(gamma=0.0)
    noise = intruder(gamma=1.0)
    for m in range(2):
        for a in range(2):
            mixed = (1 - gamma) * exact.model.transition_matrix(m, a) + gamma * noise.model.transition_matrix(m, a)
            np.testing.assert_allclose(problem.model.transition_matrix(m, a), mixed, atol=1e-12)


def test_startled_animal_is_uniform_whatever_gamma():
    animal, alarm = 1, 1
    for gamma in (0.0, 0.3):
        problem = intruder(gamma=gamma)
        np.testing.assert_allclose(problem.model.transition_matrix(animal, alarm),
                                   intruder(gamma=1.0).model.transition_matrix(animal, alarm))


def test_observed_animal_drifts_to_green_with_weight_one_minus_wander():
    wander = 0.3
    drift = intruder(gamma=0.0, animal_wander=wander).model.transition_matrix(1, 0)
    human = intruder(gamma=0.0).model.transition_matrix(0, 0)
    uniform = intruder(gamma=1.0).model.transition_matrix(1, 0)
    np.testing.assert_allclose(drift, (1 - wander) * human + wander * uniform, atol=1e-12)


def test_task_matches_the_paper():
    problem = intruder()
    task = problem.task
    assert task.horizon == 6 and task.cost_bound == 8
    assert task.thresholds == {"human": 0.9, "animal": 0.9}
    np.testing.assert_allclose(problem.priors, [0.5, 0.5])
    np.testing.assert_allclose(problem.model.costs, np.tile([1.0, 3.0], (problem.model.n_states, 1)))
    green = {problem.layout.state_label(c) for c in problem.layout.green}
    assert task.unsafe_states == green
    states = np.arange(problem.model.n_states)
    unsafe = problem.outcomes(states, np.tile([0.5, 0.5], (len(states), 1))) == Outcome.UNSAFE
    assert {problem.state_name(s) for s in states[unsafe]} == green


def test_exact_solution_is_a_probability_and_safety_costs_probability():
    problem = intruder()
    with_safety = solve_exact(problem).value
    without = solve_exact(problem.with_task(unsafe_states=frozenset())).value
    assert 0.0 < with_safety <= without <= 1.0


def test_indistinguishable_classes_cannot_be_classified():
    """gamma = 1 and a uniform animal: every model is the same random walk, mu* = 0."""
    assert solve_exact(intruder(gamma=1.0, animal_wander=1.0)).value == 0.0


@pytest.mark.parametrize("model", ["human", "animal"])
@pytest.mark.parametrize("action", ["observe", "alarm"])
def test_simulator_frequencies_match_the_model(model, action):
    problem = intruder(gamma=0.3)
    start = problem.initial_state
    env = ClassificationEnv(problem, true_model=model)
    n = 4000
    counts: dict[int, int] = {}
    env.reset(seed=11)
    for _ in range(n):
        env.reset()  # back to the start cell; the generator carries on
        obs, info = env.step(action)
        counts[obs.state] = counts.get(obs.state, 0) + 1
    m, a = problem.model_names.index(model), problem.action_names.index(action)
    row = problem.model.transition_matrix(m, a)[start]
    assert set(counts) <= set(np.flatnonzero(row))
    for s, p in enumerate(row):
        freq = counts.get(s, 0) / n
        assert abs(freq - p) <= 4.5 * math.sqrt(p * (1 - p) / n) + 1e-12, (problem.state_name(s), freq, p)


def test_env_reports_cells_costs_and_the_true_class():
    problem = intruder()
    env = ClassificationEnv(problem)
    obs, info = env.reset(seed=0, options={"true_model": "animal"})
    assert info["true_model"] == "animal" and obs.target_cells == (problem.layout.start,)
    assert obs.step == 0 and obs.observation == -1 and obs.sensor_cell is None
    obs, info = env.step("alarm")
    assert obs.step == 1 and obs.last_action == "alarm" and info["cost"] == 3.0
    (cell,) = obs.target_cells
    assert cell in next_cells(problem, problem.initial_state)
    assert obs.target_positions == ((cell[1] + 0.5, cell[0] + 0.5),)


def test_env_draws_the_true_class_from_the_prior():
    env = ClassificationEnv(intruder(**{"prior.human": 0.8, "prior.animal": 0.2}))
    draws = [env.reset(seed=k)[1]["true_model"] for k in range(2000)]
    assert abs(draws.count("human") / 2000 - 0.8) < 0.04


def test_env_rejects_unknown_options_and_actions():
    env = ClassificationEnv(intruder())
    with pytest.raises(ValueError, match="unknown option"):
        env.reset(options={"model": "human"})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="unknown action 'jump'"):
        env.step("jump")
    with pytest.raises(ValueError, match="unknown true model"):
        env.reset(options={"true_model": "alien"})


def test_closed_loop_classified_rate_of_mu_star_matches_its_value():
    """The one episode loop (simulated true class + eq. (2) + the exact policy): classified ~ P_max."""
    problem = intruder()
    planner = make_planner(PlannerSettings("exact"), problem)
    n = 1500
    wins = sum(play_episode(problem, planner, ModelWorld(problem, np.random.default_rng(k))).classified
               for k in range(n))
    value = planner.solution.value
    assert abs(wins / n - value) <= 4 * math.sqrt(value * (1 - value) / n)


@pytest.mark.parametrize("overrides, message", [
    ({"gammma": 0.1}, "--set gammma: unknown key"),
    ({"gamma": 1.5}, "intruder.gamma: 1.5 is outside"),
    ({"gamma": "high"}, "intruder.gamma: 'high' is not a finite number"),
    ({"costs.alarm": -1}, "intruder.costs.alarm: -1 is outside"),
    ({"thresholds.human": 0.4}, "intruder.thresholds.human"),
    ({"horizon": 2.5}, "intruder.horizon: 2.5 is not an integer"),
    ({"prior.human": 0.7}, "priors sum to"),
    ({"map": ["S.H", "..G", "#.x"]}, "unknown character 'x'"),
    ({"map": ["S.H", "..G", "##"]}, "intruder.map[2]: has 2 columns"),
    ({"map": ["S.H", "..G", "S.."]}, "exactly one start cell"),
    ({"map": ["S.H", "###", "..G"]}, "is not connected to the start cell"),
])
def test_bad_configuration_is_one_clear_line(overrides, message):
    with pytest.raises(ModelError, match=message.replace("[", r"\[").replace("]", r"\]")) as err:
        intruder(**overrides)
    assert "\n" not in str(err.value)


def test_custom_map_from_overrides():
    problem = intruder(map=["S..", ".#.", "G.H"], horizon=3)
    assert problem.model.n_states == 8 and problem.layout.green == ((2, 0),)
    assert problem.state_name(problem.initial_state) == "r0c0"


def test_bresenham_line_is_connected_and_ends_at_both_cells():
    rng = np.random.default_rng(2)
    for _ in range(200):
        a, b = tuple(rng.integers(-7, 8, 2)), tuple(rng.integers(-7, 8, 2))
        cells = line_cells(a, b)
        assert cells[0] == a and cells[-1] == b
        assert len(cells) == max(abs(b[0] - a[0]), abs(b[1] - a[1])) + 1
        steps = np.abs(np.diff(np.array(cells), axis=0))
        assert np.all(steps.max(axis=1) == 1)
