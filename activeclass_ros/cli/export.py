"""Write a scenario (with --set overrides) as an explicit model file that `activeclass solve` reads.

Only scenarios with an explicit HMMDP can be exported (medical, intruder); the wildlife
joint state space is far too large to enumerate.
"""

from __future__ import annotations

import argparse

from ..core.explicit_problem import ExplicitProblem
from ..core.model_file import write_model_file
from . import CommandError
from .common import add_problem_arguments, problem_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_problem_arguments(p)
    p.add_argument("--out", "-o", required=True, metavar="FILE.yaml", help="model file to write")


def run(args: argparse.Namespace) -> int:
    problem = problem_from_args(args)
    if not isinstance(problem, ExplicitProblem):
        raise CommandError(f"{args.model}: has no explicit model to export (its state space is not enumerated)")
    write_model_file(args.out, problem.model, problem.task)
    model = problem.model
    print(f"{args.out}: {model.name} with {model.n_states} states, {model.n_actions} actions, "
          f"{model.n_models} models (H={problem.horizon}, D={problem.cost_bound:g})")
    return 0
