#!/usr/bin/env bash
# System (Debian) packages the project needs beyond Python: a software Vulkan driver
# (Mesa lavapipe) so the rerun viewer can render headless, for `activeclass view`
# screenshots and test/test_view.py.  Idempotent: runs apt-get only when something is missing.
set -euo pipefail

PACKAGES=(mesa-vulkan-drivers libvulkan1 libxkbcommon-x11-0 fontconfig)

missing=()
for package in "${PACKAGES[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$package")
    fi
done
if [ ${#missing[@]} -eq 0 ]; then
    exit 0
fi
if ! command -v apt-get >/dev/null; then
    echo "system_deps: missing ${missing[*]} and no apt-get here; install them with your package manager" >&2
    exit 0
fi
SUDO=()
if [ "$(id -u)" -ne 0 ]; then
    SUDO=(sudo)
fi
echo "system_deps: installing ${missing[*]}"
"${SUDO[@]}" apt-get update -qq
DEBIAN_FRONTEND=noninteractive "${SUDO[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
