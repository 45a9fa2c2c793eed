"""Closed-loop evaluation: the exact policy's classified rate is mu*, seeding, jobs, failure causes, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from activeclass_ros.cli import main
from activeclass_ros.core.solvers import PlannerSettings
from activeclass_ros.scaleout.evaluate import evaluate
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.explicit_problem import ExplicitProblem
from activeclass_ros.core.model_file import load_model_file, model_from_dict
from activeclass_ros.core.outcome import Outcome
from activeclass_ros.core.summary import summarise, wilson_interval
from activeclass_ros.domains.scenarios import config_dir
from random_models import random_model_data


@pytest.fixture(scope="module")
def medical() -> ExplicitProblem:
    return ExplicitProblem(*load_model_file(config_dir() / "models" / "medical.yaml"))


def per_model_success(solution, model: int) -> float:
    """P(reach G | true model ``model``) under ``mu*``, by forward propagation over the unfolding.

    An edge's probability under model ``i`` is ``T_i = P(q, a, q') b'(i) / b(i)`` (eq. (2)),
    so this uses the layers only, not the simulator the evaluation runs.
    """
    reach, success = np.array([1.0]), 0.0
    for layer, below in zip(solution.layers, solution.layers[1:] + [None]):
        success += reach[layer.outcome == Outcome.CLASSIFIED].sum()
        if below is None:
            break
        on_policy = layer.edge_action == layer.best_action[layer.edge_parent]
        parent, child = layer.edge_parent[on_policy], layer.edge_child[on_policy]
        own = (layer.edge_prob[on_policy] * below.beliefs[child, model]
               / np.maximum(layer.beliefs[parent, model], 1e-300))
        reach = np.bincount(child, weights=reach[parent] * own, minlength=len(below))
    return float(success)


def test_exact_policy_succeeds_with_probability_mu_star(medical):
    exact = solve_exact(medical)
    report = evaluate(medical, PlannerSettings("exact"), episodes=3000, seed=1)
    sigma = math.sqrt(exact.value * (1 - exact.value) / report["episodes"])
    assert abs(report["classified_rate"] - exact.value) < 3.5 * sigma
    assert sum(report["outcomes"].values()) == report["episodes"] == 3000
    assert report["outcomes"]["CLASSIFIED"] == report["classified"] == report["correct"] + report["wrong"]


@pytest.mark.parametrize("model", [0, 1])
def test_exact_policy_per_true_model_matches_forward_propagation(medical, model):
    expected = per_model_success(solve_exact(medical), model)
    report = evaluate(medical, PlannerSettings("exact"), episodes=1500, seed=2, true_model=model)
    assert abs(report["classified_rate"] - expected) < 3.5 * math.sqrt(expected * (1 - expected) / 1500)
    assert set(report["per_model"]) == {medical.model_names[model]}


def test_forward_propagation_reference_averages_to_mu_star(medical):
    exact = solve_exact(medical)
    mixed = sum(p * per_model_success(exact, i) for i, p in enumerate(medical.priors))
    assert mixed == pytest.approx(exact.value, abs=1e-12)


def test_same_seed_same_report_for_any_number_of_jobs(medical):
    # 6 blocks of 4 episodes: two local worker processes run them as several tasks
    runs = [evaluate(medical, PlannerSettings("mcts", samples=200), episodes=24, seed=5, jobs=jobs, batch=4)
            for jobs in (1, 2)]
    timing = ("latency_p50", "latency_p95", "latency_max", "planning_time_p50", "planning_time_p95", "seconds")
    assert [{k: v for k, v in r.items() if k not in timing} for r in runs][0] == \
           [{k: v for k, v in r.items() if k not in timing} for r in runs][1]
    other = evaluate(medical, PlannerSettings("mcts", samples=200), episodes=24, seed=6, batch=4)
    assert (other["classified"], other["mean_cost"]) != (runs[0]["classified"], runs[0]["mean_cost"])


def test_a_tight_cost_bound_fails_by_cost_not_by_horizon():
    """Every action costs at least 1 and D = 2 < H: episodes end within two steps."""
    data = random_model_data(2)
    data["costs"] = {s: {a: 1.0 for a in data["actions"]} for s in data["states"]}
    data["task"].update(horizon=6, cost_bound=2.0, unsafe_states=[])
    problem = ExplicitProblem(*model_from_dict(data))
    report = evaluate(problem, PlannerSettings("exact"), episodes=300, seed=0)
    failures = report["outcomes"]
    assert failures["COST_EXHAUSTED"] > 0 and failures["HORIZON_REACHED"] == 0 and failures["UNSAFE"] == 0
    assert report["mean_steps"] <= 2.0 and report["mean_cost"] <= 2.0
    assert report["classified_rate"] == pytest.approx(solve_exact(problem).value, abs=0.1)


def test_wilson_interval_matches_scipy():
    from scipy import stats  # pinned in requirements.txt
    for successes, trials in [(0, 10), (7, 10), (1517, 2000), (10, 10)]:
        reference = stats.binomtest(successes, trials).proportion_ci(0.90, method="wilson")
        assert wilson_interval(successes, trials) == pytest.approx((reference.low, reference.high), abs=1e-12)


def test_bad_arguments_are_rejected(medical):
    with pytest.raises(ValueError, match="episode"):
        evaluate(medical, PlannerSettings("exact"), episodes=0)
    with pytest.raises(ValueError, match="true model"):
        evaluate(medical, PlannerSettings("exact"), episodes=5, true_model=7)


# ---------------------------------------------------------------------- CLI
def test_cli_evaluate_prints_one_json_line(capsys):
    assert main(["evaluate", "medical", "--solver", "mcts", "--samples", "100", "--episodes", "30",
                 "--seed", "3", "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    record = json.loads(lines[0])
    summary_keys = set(summarise([]))
    assert summary_keys <= set(record)
    assert record["episodes"] == 30 and record["solver"] == "mcts"
    assert sum(record["outcomes"].values()) == 30
    assert record["classified"] == record["outcomes"]["CLASSIFIED"] == record["correct"] + record["wrong"]
    assert record["classified_rate"] == record["classified"] / 30


def test_one_summary_counts_goal_correct_and_wrong_apart():
    from activeclass_ros.core.episode import EpisodeResult
    results = [EpisodeResult(Outcome.CLASSIFIED, "m1", "a", "a", 2.0, 2, (0.1,), (0.1,), 10),
               EpisodeResult(Outcome.CLASSIFIED, "m2", "b", "a", 4.0, 4, (0.2, 0.3), (0.2, 0.3), 20),
               EpisodeResult(Outcome.UNSAFE, "m1", "a", "", 1.0, 1, (0.4,), (0.4,), 5),
               EpisodeResult(Outcome.TIMEOUT)]
    s = summarise(results, seconds=3.0)
    assert (s["episodes"], s["classified"], s["correct"], s["wrong"]) == (4, 2, 1, 1)
    assert (s["classified_rate"], s["correct_rate"], s["wrong_rate"]) == (0.5, 0.25, 0.25)
    assert s["outcomes"] == {"CLASSIFIED": 2, "UNSAFE": 1, "HORIZON_REACHED": 0, "COST_EXHAUSTED": 0,
                             "TIMEOUT": 1, "ABORTED": 0, "MODEL_MISMATCH": 0}
    assert s["mean_cost"] == pytest.approx(7.0 / 3) and s["mean_steps"] == pytest.approx(7 / 3)  # decided only
    assert s["decisions"] == 4 and s["mean_simulations"] == pytest.approx(35 / 4)
    assert s["latency_max"] == 0.4 and s["latency_p50"] == pytest.approx(0.25)
    assert s["per_model"] == {"m1": {"episodes": 2, "classified_rate": 0.5, "correct_rate": 0.5},
                              "m2": {"episodes": 1, "classified_rate": 1.0, "correct_rate": 0.0}}
    assert s["classified_ci90"] == pytest.approx(list(wilson_interval(2, 4)))


def test_cli_evaluate_rejects_an_unknown_true_model(capsys):
    assert main(["evaluate", "medical", "--episodes", "3", "--true-model", "d9"]) == 2
    assert "d9" in capsys.readouterr().err


@pytest.mark.parametrize("solver", ["ams", "mcts"])
def test_cli_solve_reports_simulations(capsys, medical_exact, solver):
    assert main(["solve", "medical", "--solver", solver, "--samples", "200", "--seed", "1", "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["solver"] == solver and record["simulations"] >= 200
    # root estimates at 200 samples: sd ~0.015, bias up to +0.03 (docs/planners.md): 0.1 is > 4 sd
    assert record["action"] in ("a1", "a2", "a3") and abs(record["value"] - medical_exact.value) < 0.1
