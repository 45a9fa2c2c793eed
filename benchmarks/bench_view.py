"""`activeclass view --rrd` against bag size: throughput and peak memory; prints one JSON line.

For each size a bag of that many messages (the episodes of bags/intruder.mcap repeated,
:mod:`large_bags`) is converted by `activeclass view BAG --rrd OUT` in a child process; its
wall time, CPU time (user + system, all its threads) and peak resident set size (``wait4``'s
``ru_maxrss``) are recorded, with the load average: on a shared machine the wall time
measures the other jobs too, the CPU time much less.  Targets
(issues 13 and 23): at 1,000,000 messages at least 50,000 messages per second of CPU time
(``rate_met``) and a peak RSS under 500 MB, and memory that does not grow with the bag (streaming).

Usage: benchmarks/bench_view.py [--sizes 10000 100000] [--keep-dir DIR]
       benchmarks/bench_view.py --sizes 1000000      # the target case (~1 minute to build the bag)
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from large_bags import repeated_bag

ROOT = Path(__file__).resolve().parents[1]
TARGET_RATE = 50_000  # messages/s
TARGET_RSS_MB = 500.0


def convert(bag: Path, rrd: Path) -> dict:
    """Run `activeclass view BAG --rrd RRD` in a child; its wall seconds and peak RSS (MB)."""
    with tempfile.TemporaryFile() as err:
        started = time.perf_counter()
        child = subprocess.Popen([sys.executable, "-m", "activeclass_ros.cli", "view", str(bag), "--rrd", str(rrd)],
                                 stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(child.pid, 0)  # reaps the child: its own peak RSS, not the largest child's
        seconds = time.perf_counter() - started
        child.returncode = os.waitstatus_to_exitcode(status)
        if child.returncode != 0:
            err.seek(0)
            raise SystemExit(f"view failed: {err.read().decode().strip()}")
    return {"seconds": seconds, "cpu_seconds": usage.ru_utime + usage.ru_stime, "peak_rss_mb": usage.ru_maxrss / 1024}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000], help="messages per bag")
    p.add_argument("--keep-dir", type=Path, help="build the bags here and keep them (default: a temporary folder)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.keep_dir or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        cases = []
        for size in args.sizes:
            bag, rrd = folder / f"view_{size}.mcap", folder / f"view_{size}.rrd"
            if not bag.exists():
                repeated_bag(ROOT / "bags" / "intruder.mcap", bag, size)
            rrd.unlink(missing_ok=True)
            run = convert(bag, rrd)
            cases.append({"messages": size, "bag_mb": bag.stat().st_size / 2**20, "rrd_mb": rrd.stat().st_size / 2**20,
                          "seconds": run["seconds"], "messages_per_second": size / run["seconds"],
                          "cpu_seconds": run["cpu_seconds"], "messages_per_cpu_second": size / run["cpu_seconds"],
                          "peak_rss_mb": run["peak_rss_mb"], "load_average": os.getloadavg()[0]})
            rrd.unlink()
    largest = max(cases, key=lambda c: c["messages"])
    targets = {"messages": largest["messages"],
               "rate_met": largest["messages_per_cpu_second"] >= TARGET_RATE,  # of CPU time (issue 23)
               "rss_met": largest["peak_rss_mb"] < TARGET_RSS_MB,
               "target_rate": TARGET_RATE, "target_peak_rss_mb": TARGET_RSS_MB}
    print(json.dumps({"benchmark": "view", "cases": cases, "targets": targets}))


if __name__ == "__main__":
    main()
