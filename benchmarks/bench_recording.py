"""Recording benchmarks; prints one JSON line.

* streaming against bag size: bags of ``--sizes`` messages (the episodes of bags/intruder.mcap
  repeated, :mod:`large_bags`) are read by ``bag info`` (summary only), ``bag info --verify``
  and ``bag recover`` (every chunk); each in a fresh process, with its wall time, messages per
  second and peak RSS.  Target (issue 13), on the 1 M-message bag (``--large``): ``bag info``
  < 0.5 s, and memory that does not grow with the bag (``view --rrd``: bench_view.py);
* with ``--demo``: decision latency of `activeclass demo` with and without `--record` (runs
  alternate, so load drifts hit both alike); target: with recording within 10 % of without.

Usage: benchmarks/bench_recording.py [--sizes 10000 100000] [--large] [--demo [--rounds 2]
                                     [--episodes 20] [--planner exact] [--deadline 0]]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from activeclass_ros.bag import read_bag
from large_bags import repeated_bag

ROOT = Path(__file__).resolve().parents[1]
#: What each streaming measurement does, in its own process (``--measure NAME BAG OUT``).
MEASUREMENTS = ("info", "info_verify", "recover")
TARGETS = {"info_seconds_at_1M": 0.5}   # the summary read (info.seconds); info_command_seconds adds start-up


def demo_latency(args: argparse.Namespace, record: Path | None) -> dict:
    command = [sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "intruder", "--planner", args.planner,
               "--episodes", str(args.episodes), "--deadline", str(args.deadline), "--json"]
    if record is not None:
        command += ["--record", str(record)]
    out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=600).stdout
    summary = json.loads(out.strip().splitlines()[-1])
    return {k: summary[k] for k in ("latency_p50", "latency_p95", "timed_actions")}


def measure(name: str, bag_path: Path, out: Path) -> dict:
    """One measurement in this process: wall seconds, messages handled, peak RSS."""
    from activeclass_ros.bag.recovery import bag_summary, recover_bag

    start = time.perf_counter()
    if name == "recover":
        messages = recover_bag(read_bag(bag_path), out).messages
    else:
        messages = bag_summary(read_bag(bag_path), verify=name == "info_verify")["messages"]
    seconds = time.perf_counter() - start
    return {"seconds": seconds, "messages": messages, "messages_per_second": messages / seconds if seconds else None,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def streaming(sizes: list[int], folder: Path) -> list[dict]:
    rows = []
    for size in sizes:
        bag_path = folder / f"bag{size}.mcap"
        start = time.perf_counter()
        repeated_bag(ROOT / "bags" / "intruder.mcap", bag_path, size)
        row = {"messages": size, "bag_bytes": bag_path.stat().st_size, "write_seconds": time.perf_counter() - start}
        for name in MEASUREMENTS:
            out = folder / f"out{size}.mcap"
            result = subprocess.run([sys.executable, __file__, "--measure", name, str(bag_path), str(out)],
                                    capture_output=True, text=True, check=True, timeout=900)
            row[name] = json.loads(result.stdout.strip().splitlines()[-1])
            out.unlink(missing_ok=True)
        start = time.perf_counter()  # the whole command, interpreter start-up and imports included
        subprocess.run([sys.executable, "-m", "activeclass_ros.cli", "bag", "info", str(bag_path)],
                       capture_output=True, check=True, timeout=300)
        row["info_command_seconds"] = time.perf_counter() - start
        bag_path.unlink()
        rows.append(row)
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000], help="bag sizes in messages")
    p.add_argument("--large", action="store_true", help="also the 1,000,000-message bag of the targets")
    p.add_argument("--demo", action="store_true", help="also demo latency with and without --record")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--rounds", type=int, default=2, help="demo runs of each kind, alternating")
    p.add_argument("--planner", default="exact", help="classifier planner of the demo runs")
    p.add_argument("--deadline", type=float, default=0.0, help="classifier deadline of the demo runs (0: none)")
    p.add_argument("--measure", nargs=3, metavar=("NAME", "BAG", "OUT"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.measure:
        name, bag_path, out = args.measure
        print(json.dumps(measure(name, Path(bag_path), Path(out))))
        return
    record: dict = {"benchmark": "recording"}
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        sizes = sorted(set(args.sizes + ([1_000_000] if args.large else [])))
        record["streaming"] = streaming(sizes, folder)
        record["targets"] = TARGETS
        if args.demo:
            off, on = [], []
            for k in range(args.rounds):
                off.append(demo_latency(args, None))
                on.append(demo_latency(args, folder / f"run{k}.mcap"))
            for key in ("latency_p50", "latency_p95"):
                without = statistics.median(r[key] for r in off)
                with_ = statistics.median(r[key] for r in on)
                record[f"{key}_s"] = {"without_recording": without, "with_recording": with_,
                                      "ratio": with_ / without if without else None}
            record.update(planner=args.planner, deadline=args.deadline,
                          demo_runs={"without_recording": off, "with_recording": on})
    print(json.dumps(record))


if __name__ == "__main__":
    main()
