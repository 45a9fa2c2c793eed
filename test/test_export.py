"""`activeclass export`: a scenario written as a model file solves to the same mu*."""

from __future__ import annotations

import json

import numpy as np
import pytest

from activeclass_ros.cli import main
from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.model_file import load_model_file
from activeclass_ros.domains.scenarios import load_problem


def solve_json(capsys, *args) -> dict:
    assert main(["solve", *args, "--json"]) == 0
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.parametrize("overrides", [[], ["--set", "gamma=0.25", "-H", "5", "-D", "9"]])
def test_exported_intruder_solves_to_the_same_value(tmp_path, capsys, overrides):
    out = tmp_path / "intruder.yaml"
    assert main(["export", "intruder", *overrides, "--out", str(out)]) == 0
    capsys.readouterr()
    from_file = solve_json(capsys, str(out))
    from_scenario = solve_json(capsys, "intruder", *overrides)
    assert from_file["value"] == pytest.approx(from_scenario["value"], abs=1e-12)
    assert from_file["action"] == from_scenario["action"]
    assert from_file["nodes"] == from_scenario["nodes"]


def test_exported_model_round_trips_exactly(tmp_path):
    problem = load_problem("intruder", {"gamma": 0.3})
    out = tmp_path / "m.yaml"
    assert main(["export", "intruder", "--set", "gamma=0.3", "--out", str(out)]) == 0
    model, task = load_model_file(out)
    assert model.states == problem.model.states and model.actions == problem.model.actions
    assert task == problem.task
    np.testing.assert_array_equal(model.costs, problem.model.costs)
    for m in range(model.n_models):
        for a in range(model.n_actions):
            np.testing.assert_allclose(model.transition_matrix(m, a), problem.model.transition_matrix(m, a),
                                       rtol=0, atol=1e-15)
    assert model.metadata["map"] == problem.config["map"] and model.metadata["gamma"] == 0.3
    assert solve_exact(load_problem(str(out))).value == pytest.approx(solve_exact(problem).value, abs=1e-12)


def test_medical_exports_too(tmp_path, capsys):
    out = tmp_path / "medical.yaml"
    assert main(["export", "medical", "--out", str(out)]) == 0
    capsys.readouterr()
    assert solve_json(capsys, str(out))["value"] == pytest.approx(solve_json(capsys, "medical")["value"])


@pytest.mark.parametrize("args, message", [
    (["export", "wildlife"], "has no explicit model to export"),
    (["export", "intruder", "--set", "gama=0.2"], "--set gama: unknown key"),
    (["export", "intruder", "--set", "gamma=-0.1"], "intruder.gamma: -0.1 is outside"),
    (["solve", "wildlife", "--set", "grid_size=abc"], "wildlife.grid_size: 'abc' is not an integer"),
])
def test_errors_are_one_line(tmp_path, capsys, args, message):
    if args[0] == "export":
        args = [*args, "--out", str(tmp_path / "x.yaml")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x.yaml").exists()
