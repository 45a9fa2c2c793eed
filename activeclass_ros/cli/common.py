"""Arguments shared by several subcommands (problem selection and planner options)."""

from __future__ import annotations

import argparse
import json
import math
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Iterator

from ..core.problem import ClassificationProblem
from ..core.solvers import BACKUPS, ESTIMATORS, PLANNER_NAMES, PLANNER_OPTIONS
from ..domains.scenarios import SCENARIOS, load_problem, parse_overrides

if TYPE_CHECKING:  # the scale-out engine is imported by the commands that run episodes only
    from ..scaleout.cluster import Cluster
    from ..scaleout.engine import EpisodeRunner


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
    add_planner_option_arguments(p)


def add_planner_option_arguments(p: argparse.ArgumentParser) -> None:
    """``--exploration``, ``--estimator``, ``--backup``, ``--no-keep-statistics``: the options of ``make_planner``."""
    p.add_argument("--exploration", type=float, default=None,
                   help="UCB1 exploration constant of ams/mcts (default 1: the paper's sqrt(2 ln n / N))")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None,
                   help="CB-AMS: value a finished node stores (default max; paper: as printed; "
                        "backup: sum_k p_k V(child_k) over the estimated children)")
    p.add_argument("--backup", choices=BACKUPS, default=None,
                   help="MCTS: Q backup (default bellman, the partial Bellman backup; mean: Algorithm 3)")
    p.add_argument("--no-keep-statistics", dest="keep_statistics", action="store_const", const=False, default=None,
                   help="MCTS: drop the node statistics at every new episode (default: keep them, warm starts)")


#: Planner option -> its command-line flag.
OPTION_FLAGS = {"exploration": "--exploration", "estimator": "--estimator", "backup": "--backup",
                "keep_statistics": "--no-keep-statistics"}


def planner_options(args: argparse.Namespace, planner: str | None = None) -> dict:
    """The planner options (``make_planner``'s ``**options``) given on the command line for
    ``planner`` (default ``args.solver``).

    An option the chosen planner does not take is an error, not silently ignored.
    """
    planner = args.solver if planner is None else planner
    given = {k: getattr(args, k) for k in OPTION_FLAGS if getattr(args, k) is not None}
    unknown = sorted(set(given) - set(PLANNER_OPTIONS[planner]))
    if unknown:
        raise ValueError(f"{OPTION_FLAGS[unknown[0]]}: planner {planner!r} has no such option "
                         f"(its options: {', '.join(OPTION_FLAGS[o] for o in PLANNER_OPTIONS[planner]) or 'none'})")
    return given


def add_scaleout_arguments(p: argparse.ArgumentParser, force_help: str) -> None:
    """``--jobs``, ``--scheduler``, ``--resume`` and ``--force``: where the episodes run (docs/scale-out.md)."""
    p.add_argument("--jobs", "-j", type=int, default=1,
                   help="local worker processes, forked from this one (default 1: in this process; "
                        "a run of one task stays in this process)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on a running Dask scheduler (tcp://HOST:PORT)")
    p.add_argument("--resume", action="store_true", help="continue the results file: skip the episodes it holds")
    p.add_argument("--force", action="store_true", help=force_help)


@contextmanager
def episode_runner(cluster: Cluster, results: Path | None, args: argparse.Namespace,
                   progress: bool | None = None) -> Iterator[EpisodeRunner]:
    """An episode runner on ``cluster`` streaming to the results file ``results`` (if any), with
    ``--resume`` and ``--force`` from ``args``; the file is closed at the end."""
    from ..scaleout.engine import EpisodeRunner
    from ..scaleout.results_file import ResultsFile

    if args.resume and results is None:
        raise ValueError("--resume needs a results file (--out)")
    file = None if results is None else ResultsFile(results, resume=args.resume, force=args.force)
    try:
        yield EpisodeRunner(cluster, file, progress)
    finally:
        if file is not None:
            file.close()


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
