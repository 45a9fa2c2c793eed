"""Issue 12's wildlife targets on random layouts: MCTS (1000 simulations, 50 ms per decision).

Runs the wildlife experiment's episodes (``activeclass_ros/experiments/wildlife.py``: one
episode per random layout seed, the layout and true types from the seed) for the two target
settings, N = 50 / H = 100 and N = 100 / H = 200, on the scale-out engine, and prints one JSON
line per setting with the one summary's figures (classified, wrong and correct rates, steps,
latency, simulations per decision), then the wall time.
"""

from __future__ import annotations

import argparse
import json
import time

from activeclass_ros.core.summary import summarise
from activeclass_ros.experiments.wildlife import PLANNERS, episode_jobs
from activeclass_ros.scaleout.cluster import Cluster
from activeclass_ros.scaleout.engine import EpisodeRunner

#: The issue's target settings: (grid size N, horizon H).
TARGETS = ((50, 100), (100, 200))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=5000, help="first layout seed (default: seeds never tuned on)")
    parser.add_argument("--seeds", type=int, default=100, help="layouts per setting")
    parser.add_argument("--jobs", type=int, default=2, help="local worker processes (1: this process)")
    args = parser.parse_args()
    seeds = range(args.seed, args.seed + args.seeds)
    jobs = {case: episode_jobs("mcts-1000", PLANNERS["mcts-1000"], *case, seeds) for case in TARGETS}
    start = time.perf_counter()
    with Cluster(args.jobs) as cluster:
        done = EpisodeRunner(cluster=cluster).run([j for case in jobs.values() for j in case]).results
    for (size, horizon), case in jobs.items():
        s = summarise([done[job.name][0] for job in case])
        print(json.dumps({"grid_size": size, "horizon": horizon, "seeds": f"{seeds.start}-{seeds.stop - 1}",
                          **{k: s[k] for k in ("episodes", "classified", "classified_rate", "classified_ci90",
                                               "correct_rate", "wrong_rate", "mean_steps", "latency_p50",
                                               "latency_p95", "mean_simulations")}}))
    print(json.dumps({"wall_seconds": time.perf_counter() - start, "jobs": args.jobs}))


if __name__ == "__main__":
    main()
