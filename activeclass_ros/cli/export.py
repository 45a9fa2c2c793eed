"""Write a scenario (with --set overrides) as an explicit model file that `activeclass solve` reads.

Only scenarios with an explicit HMMDP can be exported (medical, intruder); the wildlife
joint state space is far too large to enumerate.  An existing FILE is kept unless --force is
given (never the model file read), and the file is written atomically.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..core.explicit_problem import ExplicitProblem
from ..core.model_file import write_model_file
from . import CommandError
from .common import add_problem_arguments, problem_from_args


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_problem_arguments(p)
    p.add_argument("--out", "-o", required=True, metavar="FILE.yaml", help="model file to write")
    p.add_argument("--force", action="store_true", help="replace FILE.yaml if it exists")


def run(args: argparse.Namespace) -> int:
    from ..files.outputs import check_output, safe_output

    inputs = [args.model] if Path(args.model).exists() else []
    check_output(args.out, inputs=inputs, force=args.force)  # before anything is built
    problem = problem_from_args(args)
    if not isinstance(problem, ExplicitProblem):
        raise CommandError(f"{args.model}: has no explicit model to export (its state space is not enumerated)")
    with safe_output(args.out, inputs=inputs, force=args.force) as temporary:
        write_model_file(temporary, problem.model, problem.task)
    model = problem.model
    print(f"{args.out}: {model.name} with {model.n_states} states, {model.n_actions} actions, "
          f"{model.n_models} models (H={problem.horizon}, D={problem.cost_bound:g})")
    return 0
