"""Learn the class models' transitions from labelled tracks and write them as a model file.

TRACKS are CSV files with the columns track_id,label,step,state,action (label: a model of
--like; action: the action applied at that step, empty on a track's last row) or recorded
bags (.mcap file or rosbag2 directory: observed states, applied actions, ground truth).
States, actions, costs, attributes, observations and the task come from --like (a model
file or a scenario name).  Each row T_i(s, a, .) is the posterior mean of a Dirichlet prior
of strength --prior around the classes' pooled row; the report gives the counts per class,
the thin rows, the k-fold held-out log-likelihood against --like and the fitted model's
exact mu* with a bootstrap interval over the tracks (docs/model_format.md#fitted-models).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from . import CommandError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("tracks", nargs="+", metavar="TRACKS", help="CSV files or bags of labelled tracks")
    p.add_argument("--like", required=True, metavar="MODEL",
                   help="model file or scenario name that gives states, actions, costs and the task")
    p.add_argument("--out", "-o", required=True, metavar="FILE.yaml", help="model file to write")
    p.add_argument("--prior", type=float, default=1.0, metavar="ALPHA",
                   help="strength of the Dirichlet prior, in transitions (default 1; 0: maximum likelihood)")
    p.add_argument("--fit-priors", action="store_true",
                   help="learn the class priors from the tracks too (default: keep --like's)")
    p.add_argument("--folds", type=int, default=5, help="folds of the held-out log-likelihood (default 5)")
    p.add_argument("--bootstrap", type=int, default=200, metavar="N",
                   help="resamples of the tracks for the interval of mu* (default 200; 0: none)")
    p.add_argument("--min-count", type=int, default=20, metavar="N",
                   help="a row with fewer transitions is reported as thin (default 20)")
    p.add_argument("--seed", type=int, default=0, help="seed of the folds and the bootstrap")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--json", action="store_true", help="print one JSON line")


def run(args: argparse.Namespace) -> int:
    from ..core.explicit_problem import ExplicitProblem
    from ..core.fitting import TrackBuilder, fit_report, read_track_csv
    from ..core.model_file import write_model_file
    from ..domains.scenarios import load_problem
    from .common import print_json
    from ..files.outputs import check_output, safe_output

    if args.prior < 0 or args.folds < 2 or args.bootstrap < 0 or args.min_count < 0:
        raise CommandError("need --prior >= 0, --folds >= 2, --bootstrap >= 0 and --min-count >= 0")
    inputs = [*args.tracks, *([args.like] if Path(args.like).exists() else [])]
    check_output(args.out, inputs=inputs, force=args.force)  # before the work
    problem = load_problem(args.like)
    if not isinstance(problem, ExplicitProblem):
        raise CommandError(f"--like {args.like}: has no explicit model to fit (its state space is not enumerated)")
    builder = TrackBuilder(problem.model)
    sources = []
    for path in map(Path, args.tracks):
        if path.suffix.lower() == ".csv":
            if not path.is_file():
                raise CommandError(f"{path}: no such file")
            read_track_csv(path, builder)
            sources.append({"path": str(path), "kind": "csv"})
        elif path.suffix.lower() == ".mcap" or path.is_dir():
            from ..bag.reader import read_bag
            from ..bag.tracks import add_bag_tracks

            sources.append({"path": str(path), "kind": "bag",
                            **dataclasses.asdict(add_bag_tracks(read_bag(path), builder))})
        else:
            raise CommandError(f"{path}: neither a .csv file nor a bag (.mcap file or rosbag2 directory)")
    tracks = builder.finish()
    model, report = fit_report(problem.model, problem.task, tracks, args.prior, args.fit_priors, folds=args.folds,
                               replicates=args.bootstrap, min_count=args.min_count, seed=args.seed,
                               progress=sys.stderr.isatty())
    model = dataclasses.replace(model, metadata={"fit": {"like": args.like, "sources": [s["path"] for s in sources],
                                                         **model.metadata["fit"]}})
    with safe_output(args.out, inputs=inputs, force=args.force) as temporary:
        write_model_file(temporary, model, problem.task)
    if args.json:
        print_json({"out": args.out, "like": args.like, "sources": sources, **report})
    else:
        print_report(args.out, args.like, sources, report)
    return 0


def print_report(out: str, like: str, sources: list[dict], report: dict) -> None:
    print(f"{out}: {report['model']} fitted to {report['tracks']} tracks ({report['transitions']} transitions) "
          f"from {', '.join(s['path'] for s in sources)}; Dirichlet prior of strength {report['prior_strength']:g} "
          "around the pooled rows")
    for s in sources:
        if s["kind"] == "bag":
            print(f"  {s['path']}: {s['tracks']} tracks; skipped {s['without_ground_truth']} episodes without "
                  f"ground truth and {s['single_observation']} with one observation; {s['repeated']} repeated "
                  "observations counted once" + (f"; DAMAGED: {s['damage']}" if s["damage"] else ""))
    names = list(report["classes"])
    width = max(len(n) for n in [*names, "class"])
    print(f"  {'class':<{width}}  tracks  transitions  rows seen  thin (<{report['min_count']})  unseen")
    for name, c in report["classes"].items():
        seen = f"{c['rows_seen']}/{c['rows']}"
        print(f"  {name:<{width}}  {c['tracks']:>6}  {c['transitions']:>11}  {seen:>9}  "
              f"{c['rows_thin']:>{len(str(report['min_count'])) + 7}}  {c['rows_unseen']:>6}")
    if report["thin_rows"]:
        shown = report["thin_rows"][:6]
        print("  thinnest rows (class action state: transitions): "
              + ", ".join(f"{r['class']} {r['action']} {r['state']}: {r['transitions']}" for r in shown)
              + (f" (and {len(report['thin_rows']) - len(shown)} more, --json lists them)"
                 if len(report["thin_rows"]) > len(shown) else ""))
    priors = ", ".join(f"{k} {v:.4g}" for k, v in report["priors"].items())
    print(f"  priors: {priors} ({'fitted' if report['fit_priors'] else 'from --like'})")
    held = report["held_out"]
    if held is None:
        print("  held-out log-likelihood: needs at least 2 tracks")
    else:
        impossible = (f" ({held['like_impossible']} held-out transitions impossible under --like)"
                      if held["like_impossible"] else "")
        print(f"  held-out log-likelihood ({held['folds']}-fold, {held['transitions']} transitions): "
              f"fitted {held['fitted_per_step']:.4f}, --like {like} {held['like_per_step']:.4f} nats/step{impossible}")
    mu = report["mu"]
    boot = mu["bootstrap"]
    interval = ("no bootstrap (--bootstrap 0)" if not boot["replicates"] else
                f"{boot['confidence']:.0%} bootstrap interval {boot['lower']:.4f}-{boot['upper']:.4f} "
                f"({boot['replicates']} resamples of the tracks)")
    print(f"  mu* (H={mu['horizon']}, D={mu['cost_bound']:g}): fitted {mu['fitted']:.4f}, {interval}; "
          f"--like {mu['like']:.4f}")
