"""Model files (docs/model_format.md): validation errors, the dump/load round trip, CLI errors.

Every bad file must be rejected with one :class:`ModelError` line that starts with the key it
is about (``models[0].transitions.a1.s2: row sums to 1.1, not 1``); the CLI must turn it into
one stderr line and a non-zero exit status, never a traceback.
"""

from __future__ import annotations

import copy
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from random_models import random_model_data

from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.explicit_problem import ExplicitProblem
from activeclass_ros.core.model import ModelError
from activeclass_ros.core.model_file import (ROW_TOLERANCE, load_model_file, model_from_dict, parse_model_text,
                                             write_model_file)

REPO = Path(__file__).resolve().parents[1]
MEDICAL = REPO / "config" / "models" / "medical.yaml"


def medical_data() -> dict:
    return yaml.safe_load(MEDICAL.read_text())


def rejection(text: str) -> str:
    """The one-line message a bad model file text is rejected with."""
    with pytest.raises(ModelError) as info:
        parse_model_text(text)
    message = str(info.value)
    assert "\n" not in message and message.strip() == message
    return message


def put(path: tuple, value):
    """A mutation of the decoded file: set the entry at ``path``."""
    def mutate(data):
        *parents, last = path
        for key in parents:
            data = data[key]
        data[last] = value
    return mutate


def drop(path: tuple):
    """A mutation of the decoded file: delete the entry at ``path``."""
    def mutate(data):
        *parents, last = path
        for key in parents:
            data = data[key]
        del data[last]
    return mutate


def with_observations(*mutations):
    """Give the medical example two observations (``O_i(z | s')`` tables), then apply ``mutations``."""
    def mutate(data):
        data["observations"] = ["z1", "z2"]
        for model in data["models"]:
            model["observations"] = [[0.5, 0.5], [0.9, 0.1], [1.0, 0.0]]
        for m in mutations:
            m(data)
    return mutate


SPARSE_A1 = {"s1": {"s1": 0.8, "s2": 0.2}, "s2": {"s1": 0.7, "s2": 0.2, "s3": 0.1}, "s3": {"s3": 1.0}}
T0 = ("models", 0, "transitions")

#: (mutation of medical.yaml, the key the message must start with, a phrase of the problem)
INVALID = {
    # rows of probabilities (dense and sparse), priors, numbers
    "row-sum": (put(T0 + ("a1", 1), [0.7, 0.2, 0.2]), "models[0].transitions.a1.s2", "row sums to 1.1"),
    "row-sum-beyond-tolerance": (put(T0 + ("a1", 1), [0.7, 0.2, 0.1 + 2e-9]), "models[0].transitions.a1.s2",
                                 "not 1"),
    "sparse-row-sum": (put(T0 + ("a1",), {**SPARSE_A1, "s1": {"s1": 0.5}}), "models[0].transitions.a1.s1",
                       "row sums to 0.5"),
    "negative-probability": (put(("models", 1, "transitions", "a2", 0), [0.9, -0.1, 0.2]),
                             "models[1].transitions.a2.s1.s2", "negative probability"),
    "probability-above-1": (put(T0 + ("a3", 0), [1.5, -0.5, 0.0]), "models[0].transitions.a3.s1.s1", "exceeds 1"),
    "probability-not-number": (put(T0 + ("a1", 0), ["0.8", 0.2, 0.0]), "models[0].transitions.a1.s1.s1",
                               "not a number"),
    "probability-nan": (put(T0 + ("a1", 0), [math.nan, 0.2, 0.0]), "models[0].transitions.a1.s1.s1", "not finite"),
    "priors-sum": (put(("models", 0, "prior"), 0.4), "models", "priors sum to 0.9"),
    "negative-prior": (lambda d: (put(("models", 0, "prior"), -0.5)(d), put(("models", 1, "prior"), 1.5)(d)),
                       "models[0].prior", "negative probability"),
    "negative-cost": (put(("costs", "s2", "a1"), -1), "costs.s2.a1", "negative cost"),
    # unknown names
    "unknown-initial-state": (put(("initial_state",), "s9"), "initial_state", "unknown state 's9'"),
    "unknown-unsafe-state": (put(("task", "unsafe_states"), ["s9"]), "task.unsafe_states", "unknown state 's9'"),
    "unknown-row-state": (put(T0 + ("a1",), {**SPARSE_A1, "s9": {"s1": 1.0}}), "models[0].transitions.a1.s9",
                          "unknown row"),
    "unknown-next-state": (put(T0 + ("a1",), {**SPARSE_A1, "s1": {"s9": 1.0}}), "models[0].transitions.a1.s1.s9",
                           "unknown"),
    "unknown-cost-state": (put(("costs", "s9"), {"a1": 1}), "costs.s9", "unknown"),
    "unknown-action": (put(T0 + ("a9",), SPARSE_A1), "models[0].transitions.a9", "unknown action"),
    "unknown-cost-action": (put(("costs", "s1", "a9"), 1), "costs.s1.a9", "unknown"),
    "unknown-model-attribute": (put(("models", 0, "attributes", "age"), "old"), "models[0].attributes.age",
                                "unknown attribute"),
    "unknown-task-attribute": (put(("task", "attribute"), "age"), "task.attribute", "unknown attribute 'age'"),
    "unknown-value": (put(("task", "thresholds", "3"), 0.9), "task.thresholds", "unknown value '3'"),
    "unknown-bound-value": (put(("task", "belief_bounds"), [{"attribute": "disease", "value": "7", "max": 0.9}]),
                            "task.belief_bounds[0].value", "unknown value '7'"),
    "unknown-bound-attribute": (put(("task", "belief_bounds"), [{"attribute": "age", "value": "1"}]),
                                "task.belief_bounds[0].attribute", "unknown attribute"),
    # thresholds, H, D, belief bounds
    "threshold-0.5": (put(("task", "thresholds", "1"), 0.5), "task.thresholds.1", "outside (0.5, 1]"),
    "threshold-above-1": (put(("task", "thresholds", "2"), 1.01), "task.thresholds.2", "outside (0.5, 1]"),
    "threshold-not-number": (put(("task", "thresholds", "1"), "high"), "task.thresholds.1", "not a number"),
    "no-threshold": (put(("task", "thresholds"), {}), "task.thresholds", "at least one"),
    "negative-horizon": (put(("task", "horizon"), -1), "task.horizon", "not a non-negative integer"),
    "fractional-horizon": (put(("task", "horizon"), 2.5), "task.horizon", "not an integer"),
    "negative-cost-bound": (put(("task", "cost_bound"), -1), "task.cost_bound", "not a non-negative number"),
    "cost-bound-not-number": (put(("task", "cost_bound"), "ten"), "task.cost_bound", "not a number"),
    "bound-min-above-max": (put(("task", "belief_bounds"), [{"attribute": "disease", "value": "1",
                                                            "min": 0.6, "max": 0.4}]),
                            "task.belief_bounds[0]", "lower <= upper"),
    # ragged matrices
    "ragged-row": (put(T0 + ("a1", 0), [0.8, 0.2]), "models[0].transitions.a1.s1", "ragged row (2 entries"),
    "missing-dense-row": (drop(T0 + ("a1", 2)), "models[0].transitions.a1", "has 2 rows, expected 3"),
    "ragged-costs": (put(("costs",), [[2, 5, 0], [6, 4], [7, 7, 0]]), "costs.s2", "ragged row"),
    "row-not-a-list": (put(T0 + ("a1", 0), 0.8), "models[0].transitions.a1.s1", "ragged row"),
    "sparse-row-not-mapping": (put(T0 + ("a1",), {**SPARSE_A1, "s1": [1, 0, 0]}), "models[0].transitions.a1.s1",
                               "must map names"),
    # unknown keys
    "unknown-top-key": (put(("colour",), "red"), "colour", "unknown key"),
    "unknown-model-key": (put(("models", 0, "colour"), "red"), "models[0].colour", "unknown key"),
    "unknown-task-key": (put(("task", "deadline"), 3), "task.deadline", "unknown key"),
    "unknown-bound-key": (put(("task", "belief_bounds"), [{"attribute": "disease", "value": "1", "low": 0.1}]),
                          "task.belief_bounds[0].low", "unknown key"),
    # missing keys
    **{f"missing-{key}": (drop((key,)), key, "missing")
       for key in ("states", "actions", "initial_state", "costs", "attributes", "models", "task")},
    **{f"missing-model-{key}": (drop(("models", 1, key)), f"models[1].{key}", "missing")
       for key in ("name", "prior", "attributes", "transitions")},
    **{f"missing-task-{key}": (drop(("task", key)), f"task.{key}", "missing")
       for key in ("attribute", "thresholds", "horizon")},
    "missing-action": (drop(T0 + ("a3",)), "models[0].transitions.a3", "missing action"),
    "missing-sparse-row": (put(T0 + ("a1",), {"s1": {"s1": 1.0}, "s2": {"s2": 1.0}}), "models[0].transitions.a1.s3",
                           "missing row"),
    "missing-attribute-value": (put(("models", 0, "attributes"), {}), "models[0].attributes.disease", "missing"),
    # duplicate names
    "duplicate-state": (put(("states",), ["s1", "s1", "s3"]), "states", "unique"),
    "duplicate-action": (put(("actions",), ["a1", "a2", "a2"]), "actions", "unique"),
    "duplicate-attribute": (put(("attributes",), ["disease", "disease"]), "attributes", "unique"),
    "duplicate-model": (put(("models", 1, "name"), "d1"), "models", "unique"),
    "duplicate-observation": (with_observations(put(("observations",), ["z1", "z1"])), "observations", "unique"),
    "boolean-name": (put(("states",), ["s1", "s2", True]), "states[2]", "not a name"),
    # wrong shapes
    "models-not-list": (put(("models",), {"d1": 1}), "models", "non-empty list"),
    "model-not-mapping": (put(("models", 0), "d1"), "models[0]", "must be a mapping"),
    "transitions-not-mapping": (put(T0, [[1]]), "models[0].transitions", "must map each action"),
    "task-not-mapping": (put(("task",), [1]), "task", "must be a mapping"),
    "unsafe-not-list": (put(("task", "unsafe_states"), "s3"), "task.unsafe_states", "list of state names"),
    # observation tables
    "observations-missing-in-model": (with_observations(drop(("models", 1, "observations"))),
                                      "models[1].observations", "missing"),
    "observations-undeclared": (put(("models", 0, "observations"), [[1.0]] * 3), "models[0].observations",
                                "no top-level 'observations'"),
    "observation-row-sum": (with_observations(put(("models", 1, "observations", 1), [0.9, 0.2])),
                            "models[1].observations.s2", "row sums to 1.1"),
    "observation-unknown-name": (with_observations(put(("models", 0, "observations"),
                                                       {"s1": {"z3": 1.0}, "s2": {"z1": 1.0}, "s3": {"z1": 1.0}})),
                                 "models[0].observations.s1.z3", "unknown"),
    "observation-ragged": (with_observations(put(("models", 0, "observations", 2), [1.0])),
                           "models[0].observations.s3", "ragged row"),
}


@pytest.mark.parametrize("mutate, key, problem", INVALID.values(), ids=INVALID.keys())
def test_bad_file_is_rejected_with_one_line_naming_the_key(mutate, key, problem):
    data = medical_data()
    mutate(data)
    message = rejection(yaml.safe_dump(data))
    assert message.startswith(f"{key}:"), message
    assert problem in message, message


def test_valid_variants_are_accepted():
    """The tolerance 1e-9 of row sums, lambda = 1, D = null (no bound), observation tables."""
    for mutate in (put(T0 + ("a1", 1), [0.7, 0.2, 0.1 + ROW_TOLERANCE / 2]), put(("task", "thresholds", "1"), 1),
                   put(T0 + ("a1",), SPARSE_A1), with_observations()):
        data = medical_data()
        mutate(data)
        parse_model_text(yaml.safe_dump(data))
    data = medical_data()
    data["task"]["cost_bound"] = None
    assert parse_model_text(yaml.safe_dump(data))[1].cost_bound == math.inf


TEXTS = {
    "not-yaml": ("states: [s1, s2\nactions: x", "not valid YAML at line 2"),
    "python-tag": ("!!python/object/apply:os.system ['echo hi']", "not valid YAML"),  # safe loading
    "duplicate-key": (MEDICAL.read_text().replace("s2: {a1: 6", "s1: {a1: 6"), "duplicate key 's1'"),
    "top-level-list": ("- states\n- actions", "top level must be a mapping"),
    "empty": ("", "top level must be a mapping"),
    "yes-is-a-boolean": (MEDICAL.read_text().replace("s3", "yes"), "states[2]: True is not a name"),
}


@pytest.mark.parametrize("text, problem", TEXTS.values(), ids=TEXTS.keys())
def test_bad_text_is_rejected_with_one_line(text, problem):
    assert problem in rejection(text)


def test_unreadable_path_is_one_line(tmp_path):
    with pytest.raises(ModelError, match=r"cannot read"):
        load_model_file(tmp_path)


# ------------------------------------------------------------------------- round trip
def assert_same(first, second):
    (m1, t1), (m2, t2) = first, second
    for name in ("name", "states", "actions", "initial_state", "attributes", "model_names", "model_values",
                 "observations"):
        assert getattr(m1, name) == getattr(m2, name), name
    np.testing.assert_array_equal(m1.costs, m2.costs)
    np.testing.assert_array_equal(m1.priors, m2.priors)
    for name in ("indptr", "next_state", "prob"):
        np.testing.assert_array_equal(getattr(m1.transitions, name), getattr(m2.transitions, name))
    if m1.observation_prob is None:
        assert m2.observation_prob is None
    else:
        np.testing.assert_array_equal(m1.observation_prob, m2.observation_prob)
    assert t1 == t2


@pytest.mark.parametrize("seed", [0, 1, 2, 4, 6, 7, 10])
def test_random_model_round_trip(tmp_path, seed):
    """Dense (even seeds) and sparse (odd seeds) files; C1 x C2, belief bounds, observations, D = null."""
    data = random_model_data(seed, multi_attribute=seed % 3 == 1, observations=seed % 4 == 2)
    loaded = model_from_dict(copy.deepcopy(data))
    write_model_file(tmp_path / "model.yaml", *loaded)
    assert_same(loaded, load_model_file(tmp_path / "model.yaml"))


def test_medical_round_trip_dense_to_sparse(tmp_path):
    """medical.yaml is dense; the dump is sparse: both forms load to the same arrays."""
    loaded = load_model_file(MEDICAL)
    write_model_file(tmp_path / "medical.yaml", *loaded)
    assert isinstance(yaml.safe_load((tmp_path / "medical.yaml").read_text())["models"][0]["transitions"]["a1"], dict)
    assert_same(loaded, load_model_file(tmp_path / "medical.yaml"))
    np.testing.assert_array_equal(loaded[0].transition_matrix(1, 2), [[0.3, 0.7, 0], [0.1, 0.3, 0.6], [0, 0, 1]])


def test_documented_examples_load():
    """The complete files of docs/model_format.md load, and its sparse snippet equals the dense form."""
    blocks = re.findall(r"```yaml\n(.*?)```", (REPO / "docs" / "model_format.md").read_text(), re.S)
    complete = [b for b in blocks if b.startswith("# complete model file")]
    assert len(complete) == 2
    loaded = [parse_model_text(text) for text in complete]
    assert loaded[1][0].observations == ("loud", "quiet") and loaded[1][1].belief_bounds
    sparse = yaml.safe_load(complete[0])
    sparse["models"][1]["transitions"] = yaml.safe_load(blocks[1])["transitions"]
    assert_same(loaded[0], model_from_dict(sparse))


# ------------------------------------------------------------------------- command line
def run_solve(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "ACTIVECLASS_DEBUG"}
    return subprocess.run([str(Path(sys.executable).with_name("activeclass")), "solve", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=60)


def model_file(text: str):
    """CLI arguments naming a file with ``text`` in the test's temporary folder."""
    def make_args(tmp: Path) -> list[str]:
        (tmp / "model.yaml").write_text(text)
        return [str(tmp / "model.yaml")]
    return make_args


def bad_row_text() -> str:
    data = medical_data()
    put(T0 + ("a1", 1), [0.7, 0.2, 0.2])(data)
    return yaml.safe_dump(data)


CLI_ERRORS = {
    "no-such-file": (lambda tmp: ["no/such/model.yaml"], "no such model file"),
    "directory": (lambda tmp: [str(tmp)], "cannot read"),
    "not-yaml": (model_file("a: ["), "not valid YAML"),
    "bad-row": (model_file(bad_row_text()), "models[0].transitions.a1.s2: row sums to 1.1"),
    "negative-horizon": (lambda tmp: ["medical", "-H", "-1"], "task.horizon"),
    "bad-threshold": (lambda tmp: ["medical", "--set", "thresholds.1=0.4"], "task.thresholds.1"),
    "unknown-override": (lambda tmp: ["medical", "--set", "colour=red"], "--set colour"),
    "malformed-override": (lambda tmp: ["medical", "--set", "horizon"], "expected key=value"),
}


@pytest.mark.parametrize("make_args, problem", CLI_ERRORS.values(), ids=CLI_ERRORS.keys())
def test_cli_error_is_one_line_without_traceback(tmp_path, make_args, problem):
    result = run_solve(*make_args(tmp_path))
    assert result.returncode != 0
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert problem in lines[0]


def test_cli_usage_error_is_one_line():
    result = run_solve("medical", "-H", "x")
    assert result.returncode != 0 and len(result.stderr.strip().splitlines()) == 1


def test_cli_solves_a_model_file(tmp_path):
    """The file route of ``activeclass solve`` gives the solver's value for the dumped file."""
    loaded = load_model_file(MEDICAL)
    write_model_file(tmp_path / "medical.yaml", *loaded)
    result = run_solve(str(tmp_path / "medical.yaml"), "--json")
    assert result.returncode == 0, result.stderr
    record = yaml.safe_load(result.stdout)
    assert record["value"] == pytest.approx(solve_exact(ExplicitProblem(*loaded)).value, abs=1e-12)
    assert record["action"] == "a2"
