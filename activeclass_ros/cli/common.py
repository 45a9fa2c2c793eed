"""Arguments shared by several subcommands (problem selection and planner options)."""

from __future__ import annotations

import argparse
import json
import math

from ..core.problem import ClassificationProblem
from ..core.solvers import PLANNER_NAMES
from ..domains.scenarios import SCENARIOS, load_problem, parse_overrides


def add_problem_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help=f"model file (YAML) or scenario name ({', '.join(SCENARIOS)})")
    p.add_argument("--horizon", "-H", type=int, help="step bound H (overrides the file)")
    p.add_argument("--cost-bound", "-D", type=float, help="cost bound D (overrides the file)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="override a scenario or task setting (repeatable), e.g. --set gamma=0.2")


def add_planner_arguments(p: argparse.ArgumentParser, flag: str = "--solver") -> None:
    p.add_argument(flag, dest="solver", choices=PLANNER_NAMES, default="exact", help="planner")
    p.add_argument("--samples", "-N", type=int, default=1000, help="samples N (CB-AMS N_i, MCTS simulations)")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--time-limit", type=float, default=None, help="wall-clock limit per decision, seconds")


def problem_from_args(args: argparse.Namespace) -> ClassificationProblem:
    overrides = parse_overrides(args.set)
    if args.horizon is not None:
        overrides["horizon"] = args.horizon
    if args.cost_bound is not None:
        overrides["cost_bound"] = args.cost_bound
    return load_problem(args.model, overrides)


def print_json(record: dict) -> None:
    """One JSON line (infinite numbers become null)."""
    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x
    print(json.dumps(clean(record)), flush=True)
