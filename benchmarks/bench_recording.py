"""Recording and conversion benchmarks; prints one JSON line.

* decision latency of `activeclass demo` with and without `--record` (runs alternate, so load
  drifts hit both alike); target: with recording within 10 % of without;
* converting a 10,000-message bag (episodes of bags/intruder.mcap repeated) to .rrd;
  target: under 5 s.

Usage: benchmarks/bench_recording.py [--episodes 20] [--rounds 2] [--messages 10000]
                                    [--planner exact] [--deadline 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from activeclass_ros.bag import BagWriter, read_bag
from activeclass_ros.online.interface import DECISION_TYPE, GROUND_TRUTH_TYPE
from activeclass_ros.viz.convert import bag_to_rrd

ROOT = Path(__file__).resolve().parents[1]


def demo_latency(args: argparse.Namespace, record: Path | None) -> dict:
    command = [sys.executable, "-m", "activeclass_ros.cli", "demo", "--scenario", "intruder", "--planner", args.planner,
               "--episodes", str(args.episodes), "--deadline", str(args.deadline), "--json"]
    if record is not None:
        command += ["--record", str(record)]
    out = subprocess.run(command, capture_output=True, text=True, check=True, timeout=600).stdout
    summary = json.loads(out.strip().splitlines()[-1])
    return {k: summary[k] for k in ("latency_p50", "latency_p95", "timed_actions")}


def large_bag(source: Path, target: Path, messages: int) -> int:
    """Repeat the episodes of ``source`` (renumbered, shifted in time) up to ``messages`` messages."""
    bag = read_bag(source)
    span = bag.messages[-1].log_time - bag.messages[0].log_time + 10**8
    written = 0
    with BagWriter(target, metadata=bag.metadata) as writer:
        ids = {c.id: writer.add_topic(c.topic, c.type_name, definition=c.definition, channel_metadata=c.metadata)
               for c in bag.channels.values()}
        episodes = 1 + max(bag.decode(m).episode for m in bag.of_type(DECISION_TYPE) + bag.of_type(GROUND_TRUTH_TYPE))
        copy = 0
        while written < messages:
            for m in bag.messages:
                if written >= messages:
                    break
                decoded = bag.decode(m)
                renumbered = dataclasses.replace(decoded, episode=decoded.episode + copy * episodes)
                data = bag.encode(renumbered, m.channel.type_name)
                writer.write(ids[m.channel.id], data, m.log_time + copy * span)
                written += 1
            copy += 1
    return written


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--rounds", type=int, default=2, help="demo runs of each kind, alternating")
    p.add_argument("--messages", type=int, default=10000)
    p.add_argument("--planner", default="exact", help="classifier planner of the demo runs")
    p.add_argument("--deadline", type=float, default=0.0, help="classifier deadline of the demo runs (0: none)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        off, on = [], []
        for k in range(args.rounds):
            off.append(demo_latency(args, None))
            on.append(demo_latency(args, folder / f"run{k}.mcap"))
        p50_off = statistics.median(r["latency_p50"] for r in off)
        p50_on = statistics.median(r["latency_p50"] for r in on)
        p95_off = statistics.median(r["latency_p95"] for r in off)
        p95_on = statistics.median(r["latency_p95"] for r in on)

        big = folder / "big.mcap"
        count = large_bag(ROOT / "bags" / "intruder.mcap", big, args.messages)
        start = time.perf_counter()
        bag = read_bag(big)
        read_seconds = time.perf_counter() - start
        result = bag_to_rrd(bag, folder / "big.rrd")
        convert_seconds = time.perf_counter() - start
        rrd_bytes = (folder / "big.rrd").stat().st_size
    print(json.dumps({
        "benchmark": "recording", "planner": args.planner, "deadline": args.deadline,
        "latency_p50_s": {"without_recording": p50_off, "with_recording": p50_on,
                          "ratio": p50_on / p50_off if p50_off else None},
        "latency_p95_s": {"without_recording": p95_off, "with_recording": p95_on,
                          "ratio": p95_on / p95_off if p95_off else None},
        "demo_runs": {"without_recording": off, "with_recording": on},
        "convert": {"messages": count, "logged": result.messages, "read_seconds": read_seconds,
                    "total_seconds": convert_seconds, "rrd_bytes": rrd_bytes, "target_seconds": 5.0},
    }))


if __name__ == "__main__":
    main()
