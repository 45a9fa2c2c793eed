#!/usr/bin/env bash
# Regenerate the sample recordings in bags/ with `activeclass demo --record` (about a minute).
# Deterministic settings (no deadline, fixed seeds), so `activeclass replay bags/X.mcap --check`
# reproduces every recorded decision; the tests and docs/recording.md use these files.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-.venv/bin/python}"
demo() { "$PYTHON" -m activeclass_ros.cli demo --deadline 0 --force "$@"; }  # regenerates: replaces the bags

# Intruder (Sec. 5.2): seed 3 gives hostile (human) and animal targets among its 6 episodes.
demo --scenario intruder --planner exact --episodes 6 --seed 3 --record bags/intruder.mcap
# Wildlife (Sec. 5.3): UAV and two animals, MCTS with a fixed sample budget.
demo --scenario wildlife --planner mcts --samples 50 --episodes 2 --seed 1 --record bags/wildlife.mcap
# Medical diagnosis and treatment (Example 1 / Sec. 5.1).
demo --scenario medical --planner exact --episodes 6 --seed 0 --record bags/medical.mcap

for bag in bags/intruder.mcap bags/wildlife.mcap bags/medical.mcap; do
    "$PYTHON" -m activeclass_ros.cli replay "$bag" --check >/dev/null
    echo "$bag: $(stat -c %s "$bag") bytes, replay identical"
done
