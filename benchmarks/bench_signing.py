"""The cost of signed messages: demo latency p95 with and without ``--keystore``; prints JSON.

For each target count (default 1 and 20) ``activeclass demo`` runs ``--rounds`` times unsigned
and signed, alternating (so a change in the machine's load hits both alike), with the demo's
defaults (intruder, MCTS 1000 samples, deadline 0.1 s); printed per count and mode: the
observation -> action latency p50/p95 over all rounds' decisions (the demo's header stamps:
the observation's is set before the simulator signs it, so the simulator's signing, the
transport, the classifier's verification and its planning are inside; the action's is set
before the classifier signs it), the outcome counts, and the p95 ratio signed / unsigned.
Then, without ROS, the time of one sign (serialize, seal) and one verify (deserialize, check)
per message type, the median of ``--repeat`` (microseconds).

Usage: ``.venv/bin/python benchmarks/bench_signing.py [--targets 1 20] [--episodes 20 3]
[--rounds 2] [--repeat 2000]``.  On a shared 2-core machine the latencies depend on what the
other jobs leave free (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np


def demo(targets: int, episodes: int, keystore: str | None) -> dict:
    command = [sys.executable, "-m", "activeclass_ros.cli", "demo", "--targets", str(targets), "--episodes",
               str(episodes), "--json", *(["--keystore", keystore] if keystore else [])]
    result = subprocess.run(command, capture_output=True, text=True, timeout=1200)
    if result.returncode != 0:
        raise SystemExit(f"demo failed ({result.returncode}):\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def message_costs(keystore: str, repeat: int) -> dict:
    """Median microseconds of signing and of verifying one message of each signed type."""
    import rclpy  # noqa: F401 - the ROS libraries (the serialization below)
    from rclpy.serialization import deserialize_message, serialize_message

    from activeclass_msgs.msg import Belief, ClassificationDecision, PlannedAction, TargetObservation
    from activeclass_ros.nodes.trust import type_name
    from activeclass_ros.online.senders import ALLOWED_SENDERS
    from activeclass_ros.trust.keystore import load_private_key, load_public_keys
    from activeclass_ros.trust.verifier import Signer, Verifier

    samples = {
        TargetObservation: ("simulator", TargetObservation(target_id="t0", scenario="intruder", state="r3c5")),
        PlannedAction: ("classifier", PlannedAction(target_id="t0", action="observe", planner="mcts")),
        Belief: ("classifier", Belief(target_id="t0", model_names=["human", "animal"], probabilities=[0.3, 0.7])),
        ClassificationDecision: ("classifier", ClassificationDecision(target_id="t0", value="animal")),
    }
    out = {}
    for msg_type, (identity, msg) in samples.items():
        signer = Signer(identity, load_private_key(keystore, identity))
        verifier = Verifier(load_public_keys(keystore), ALLOWED_SENDERS)
        name = type_name(msg)
        sign_s, verify_s = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            msg.signature.sender, msg.signature.counter = signer.name, signer.next_counter()
            data = signer.seal(name, serialize_message(msg))
            t1 = time.perf_counter()
            got = deserialize_message(data, msg_type)
            assert verifier.check(name, data, got.signature.sender, got.signature.counter) is None
            t2 = time.perf_counter()
            sign_s.append(t1 - t0)
            verify_s.append(t2 - t1)
        out[msg_type.__name__] = {"sign_us": float(np.median(sign_s) * 1e6),
                                  "verify_us": float(np.median(verify_s) * 1e6), "bytes": len(data)}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--targets", type=int, nargs="+", default=[1, 20])
    p.add_argument("--episodes", type=int, nargs="+", default=[20, 3], help="episodes per demo, one per target count")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--repeat", type=int, default=2000)
    args = p.parse_args()
    from activeclass_ros.trust.keystore import init_keystore

    with tempfile.TemporaryDirectory(prefix="bench-signing-") as tmp:
        keystore = os.path.join(tmp, "keys")
        init_keystore(keystore)
        print(json.dumps({"load_average": os.getloadavg(), "messages": message_costs(keystore, args.repeat)}),
              flush=True)
        for targets, episodes in zip(args.targets, args.episodes):
            runs: dict[str, list[dict]] = {"unsigned": [], "signed": []}
            for round_ in range(args.rounds):
                order = ("unsigned", "signed") if round_ % 2 == 0 else ("signed", "unsigned")
                for mode in order:
                    runs[mode].append(demo(targets, episodes, keystore if mode == "signed" else None))
            row = {"targets": targets, "episodes": episodes, "rounds": args.rounds,
                   "load_average": os.getloadavg()}
            for mode, results in runs.items():
                p95 = float(np.median([r["latency_p95"] for r in results]))
                p50 = float(np.median([r["latency_p50"] for r in results]))
                outcomes: dict[str, int] = {}
                for r in results:
                    for k, v in r["outcomes"].items():
                        outcomes[k] = outcomes.get(k, 0) + v
                row[mode] = {"latency_p50_ms": p50 * 1e3, "latency_p95_ms": p95 * 1e3,
                             "p95_per_round_ms": [r["latency_p95"] * 1e3 for r in results],
                             "outcomes": {k: v for k, v in outcomes.items() if v}}
            row["p95_ratio_signed_unsigned"] = row["signed"]["latency_p95_ms"] / row["unsigned"]["latency_p95_ms"]
            print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
