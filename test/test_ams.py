"""CB-AMS (Algorithm 2) against the exact optimum: estimators, policy, memo, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from activeclass_ros.core import ams
from activeclass_ros.core.ams import CBAMSPlanner
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.domains.scenarios import load_problem
from random_models import RANDOM_CASES, random_problem


def root_estimates(problem, samples: int, seeds, estimator: str = "max") -> np.ndarray:
    return np.array([CBAMSPlanner(problem, samples=samples, seed=s, estimator=estimator).plan(problem.root()).value
                     for s in seeds])


def test_max_estimator_is_within_002_of_mu_star_at_300_samples(medical, medical_exact):
    estimates = root_estimates(medical, 300, range(6))
    assert abs(estimates.mean() - medical_exact.value) < 0.02


def test_estimates_converge_to_mu_star_as_samples_grow(medical, medical_exact):
    error = {n: np.abs(root_estimates(medical, n, range(4)) - medical_exact.value).mean() for n in (20, 1000)}
    assert error[1000] < 0.5 * error[20]
    assert error[1000] < 0.015


def test_paper_estimator_underestimates_and_climbs_towards_mu_star(medical, medical_exact):
    """Line 21 averages over every sample, so ``P~`` sits below ``mu*`` and rises with ``N_i``."""
    low, high = (root_estimates(medical, n, range(4), estimator="paper").mean() for n in (100, 1000))
    assert low < high < medical_exact.value - 0.03


@pytest.mark.parametrize("seed,options", RANDOM_CASES)
def test_random_models_estimate_and_policy_match_exact(seed, options):
    problem = random_problem(seed, **options)
    exact = solve_exact(problem)
    assert 0.05 < exact.value < 0.99  # the case is not trivial
    result = CBAMSPlanner(problem, samples=400, seed=seed).plan(problem.root())
    q_star = exact.layers[0].q_values[0]
    assert abs(result.value - exact.value) < 0.06
    assert q_star[result.action] > exact.value - 0.03  # the extracted action is (near) optimal


def test_memoised_node_is_answered_without_new_samples(medical):
    """Policy extraction at a reached node reuses the values computed from the root."""
    planner = CBAMSPlanner(medical, samples=50, seed=3)
    first = planner.plan(medical.root())
    succ = medical.successors(medical.root(), first.action)
    child = medical.step_node(medical.root(), first.action, succ.next_state[0], succ.observation[0],
                              succ.next_belief[0])
    again = planner.plan(child)
    assert again.simulations == 0 and again.stats["complete"]
    means = [-1.0 if v is None else v for v in again.stats["action_values"]]
    assert again.action == int(np.argmax(means))
    planner.reset()
    assert planner.plan(child).simulations > 0  # a new episode forgets the memo


def test_same_seed_same_estimate_whatever_the_cache_holds(medical):
    fresh = CBAMSPlanner(medical, samples=80, seed=11).plan(medical.root())
    warmed = CBAMSPlanner(medical, samples=80, seed=99)
    warmed.plan(medical.root())  # fills the belief graph
    warmed.reset(seed=11)
    again = warmed.plan(medical.root())
    assert (again.value, again.action, again.simulations) == (fresh.value, fresh.action, fresh.simulations)
    other = CBAMSPlanner(medical, samples=80, seed=12).plan(medical.root())
    assert other.value != fresh.value


def test_compiled_and_plain_python_kernels_agree(medical, monkeypatch):
    short = medical.with_task(horizon=4)
    compiled = CBAMSPlanner(short, samples=12, seed=4).plan(short.root())
    assert hasattr(ams.cbams_kernel, "py_func"), "the kernel is not compiled: numba (requirements.txt) is missing"
    monkeypatch.setattr(ams, "cbams_kernel", ams.cbams_kernel.py_func)
    plain = CBAMSPlanner(short, samples=12, seed=4).plan(short.root())
    assert (plain.value, plain.action, plain.simulations) == (compiled.value, compiled.action, compiled.simulations)


def test_deadline_returns_a_partial_estimate(medical):
    result = CBAMSPlanner(medical, samples=3000, seed=0, time_limit=0.01).plan(medical.root())
    assert result.action is not None and not result.stats["complete"]
    assert result.value == result.stats["action_values"][result.action]  # the "max" estimator so far


def test_bad_arguments_are_rejected(medical):
    with pytest.raises(ValueError, match="estimator"):
        CBAMSPlanner(medical, estimator="median")
    with pytest.raises(ValueError, match="at least one sample"):
        CBAMSPlanner(medical, samples=0)


def test_backup_estimator_is_near_exact_where_max_is_biased(medical, medical_exact):
    """Backing up sum_k p_k V(q'_k) over the cached distributions removes the sampling noise of each
    stage: at N_i = 100 the backup estimates lie within 1e-3 of mu*, the max estimator's 0.02+ above."""
    backup = root_estimates(medical, 100, range(3), estimator="backup")
    biased = root_estimates(medical, 100, range(3))
    assert np.abs(backup - medical_exact.value).max() < 1e-3
    assert (biased - medical_exact.value).min() > 0.02


def test_backup_policy_is_the_argmax_of_the_backed_up_values(medical):
    result = CBAMSPlanner(medical, samples=60, seed=2, estimator="backup").plan(medical.root())
    values = [-np.inf if v is None else v for v in result.stats["action_values"]]
    assert result.action == int(np.argmax(values))
    assert result.value == max(values)  # the root's stored value is its best backed-up action value


def test_closed_graph_gives_the_exact_value(medical, medical_exact):
    """The medical example's graph is closed after one decision: the interval is mu* itself."""
    result = CBAMSPlanner(medical, samples=30, seed=1).plan(medical.root())
    assert result.stats["closed"]
    assert result.stats["exact_value"] == pytest.approx(medical_exact.value, abs=1e-12)
    assert result.stats["interval"][0] == result.stats["interval"][1]


def test_open_graph_interval_brackets_mu_star():
    """Intruder at H = 8, D = 12 (3,200 nodes): N_i = 2 leaves actions unenumerated, a proper
    interval around mu*; with N_i = 20 the graph closes and the interval is mu*."""
    intruder = load_problem("intruder").with_task(horizon=8, cost_bound=12.0)
    mu = solve_exact(intruder).value
    result = CBAMSPlanner(intruder, samples=2, seed=1).plan(intruder.root())
    low, high = result.stats["interval"]
    assert not result.stats["closed"] and result.stats["exact_value"] is None
    assert low - 1e-12 <= mu <= high + 1e-12 and high - low > 0.01
    closed = CBAMSPlanner(intruder, samples=20, seed=1).plan(intruder.root())
    assert closed.stats["closed"] and closed.stats["exact_value"] == pytest.approx(mu, abs=1e-12)
