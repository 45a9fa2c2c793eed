"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest

from activeclass_ros.core.exact import solve_exact
from activeclass_ros.core.explicit_problem import ExplicitProblem
from activeclass_ros.core.model_file import load_model_file
from activeclass_ros.domains.scenarios import config_dir


@pytest.fixture(scope="module")
def medical() -> ExplicitProblem:
    """The paper's medical example (config/models/medical.yaml)."""
    return ExplicitProblem(*load_model_file(config_dir() / "models" / "medical.yaml"))


@pytest.fixture(scope="module")
def medical_exact(medical):
    """Its exact solution (mu* = 0.7588255 at H = 6)."""
    return solve_exact(medical)
