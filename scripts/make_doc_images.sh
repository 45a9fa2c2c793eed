#!/usr/bin/env bash
# Regenerate docs/images/view_*.png (the README picture is view_intruder.png) from the sample
# bags: `activeclass view --screenshot` in a headless viewer (needs a Vulkan driver: mesa's
# lavapipe, scripts/system_deps.sh), then reduced to 256 colours so each stays under 300 kB.
# Intruder opens on episode 3 (classified animal), medical on episode 4 (classified after 5
# steps), wildlife on its last episode.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-.venv/bin/python}"
export WGPU_BACKEND="${WGPU_BACKEND:-vulkan}"
scratch="$(mktemp -d)"
trap 'rm -rf "$scratch"' EXIT

shot() {  # shot NAME [view options...]
    local name="$1"; shift
    "$PYTHON" -m activeclass_ros.cli view "bags/$name.mcap" --rrd "$scratch/$name.rrd" \
        --screenshot "$scratch/$name.png" "$@" >/dev/null
    "$PYTHON" - "$scratch/$name.png" "docs/images/view_$name.png" <<'PY'
import os, sys
from PIL import Image
source, target = sys.argv[1:]
Image.open(source).convert("RGB").quantize(colors=256).save(target + ".tmp.png", optimize=True)
os.replace(target + ".tmp.png", target)
PY
    echo "docs/images/view_$name.png: $(stat -c %s "docs/images/view_$name.png") bytes"
}

shot intruder --episode 3
shot medical --episode 4
shot wildlife
