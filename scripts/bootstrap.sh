#!/usr/bin/env bash
# Create/refresh the virtual environment at $1 (default .venv) with every pinned dependency,
# the activeclass_msgs interface package and this package (editable). Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${1:-.venv}"
PYTHON="${PYTHON:-python3}"

if [ ! -x "$VENV/bin/python" ]; then
    echo "bootstrap: creating $VENV"
    "$PYTHON" -m venv "$VENV"
fi
PIP=("$VENV/bin/python" -m pip --disable-pip-version-check -q)
echo "bootstrap: installing Python dependencies (requirements.txt)"
"${PIP[@]}" install -r requirements.txt 2> >(grep -v "^WARNING: Location" >&2)
if [ -f scripts/build_msgs.sh ]; then
    echo "bootstrap: ROS 2 wheels and activeclass_msgs"
    bash scripts/build_msgs.sh "$VENV"
fi
if [ -f scripts/system_deps.sh ]; then
    bash scripts/system_deps.sh
fi
echo "bootstrap: installing activeclass_ros (editable)"
"${PIP[@]}" install --no-deps --no-build-isolation -e . 2> >(grep -v "^WARNING: Location" >&2)
echo "bootstrap: done"
