#!/usr/bin/env bash
# Build and install the activeclass_msgs ROS 2 interface package into a venv,
# using the ROS 2 "kilted" wheels from PyPI (no system ROS install needed).
#
#   scripts/build_msgs.sh [VENV]        # VENV defaults to <repo>/.venv
#   scripts/build_msgs.sh --force [VENV]
#
# Afterwards `VENV/bin/python -c "import activeclass_msgs.msg"` works with no
# environment variables set. The script is idempotent: when the venv already
# holds a build of the current sources (msg_defs/activeclass_msgs,
# requirements-ros.txt, this script) it only checks the import and exits.
#
# Needs: python3.11 venv with headers (Python.h), cmake >= 3.20, a C and C++
# compiler and make (Debian: apt-get install cmake g++ make python3.11-dev).
# Writes only into VENV (build tree: VENV/var/build/activeclass_msgs).
set -Eeuo pipefail

die() {
  echo "build_msgs.sh: ERROR: $*" >&2
  exit 1
}
step() { echo "build_msgs.sh: $*"; }

FORCE=0
if [[ "${1:-}" == "--force" ]]; then
  FORCE=1
  shift
fi
if [[ "${1:-}" == "-h" || "${1:-}" == "--help" ]]; then
  sed -n '2,15p' "$0"
  exit 0
fi

REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PKG_SRC="$REPO_ROOT/msg_defs/activeclass_msgs"
REQS_ROS="$REPO_ROOT/requirements-ros.txt"
REQS_MAIN="$REPO_ROOT/requirements.txt"

VENV="${1:-$REPO_ROOT/.venv}"
[[ -d "$VENV" ]] || die "venv '$VENV' does not exist (create it with: python3.11 -m venv '$VENV')"
VENV="$(cd "$VENV" && pwd)"
PY="$VENV/bin/python"
[[ -x "$PY" ]] || die "'$PY' not found: '$VENV' is not a Python venv"
[[ -f "$PKG_SRC/package.xml" ]] || die "package sources not found at $PKG_SRC"
[[ -f "$REQS_ROS" ]] || die "$REQS_ROS not found"

STAMP="$VENV/share/activeclass_msgs/.build_msgs.stamp"
BUILD_DIR="${ACTIVECLASS_MSGS_BUILD_DIR:-$VENV/var/build/activeclass_msgs}"
LOG="$BUILD_DIR/build_msgs.log"

# Run a python with a clean ROS-related environment, so that a sourced system
# ROS (or a parent bootstrapped process) cannot leak in.
clean_env=(env -u PYTHONPATH -u LD_LIBRARY_PATH -u AMENT_PREFIX_PATH
  -u CMAKE_PREFIX_PATH -u COLCON_PREFIX_PATH -u ROS_DISTRO -u ROS_VERSION
  -u _ROS_WHEELS_BOOTSTRAP_COMPLETE -u RMW_IMPLEMENTATION)

# The interface package and the standard messages the nodes use (diagnostics, markers, /clock,
# lifecycle): a venv from before one of them was pinned is brought up to date.
import_check() {
  "${clean_env[@]}" "$PY" -c 'import activeclass_msgs.msg, activeclass_msgs.srv
import diagnostic_msgs.msg, visualization_msgs.msg, rosgraph_msgs.msg, lifecycle_msgs.srv' 2>&1
}

# One build per venv at a time (others share the venv); a second run waits
# and then usually finds everything up to date.
mkdir -p "$VENV/var/build"
if command -v flock >/dev/null; then
  exec 9>"$VENV/var/build/.build_msgs.lock"
  if ! flock -n 9; then
    step "another build_msgs.sh is running on $VENV; waiting for it"
    flock 9
  fi
fi

# ---------------------------------------------------------------- fingerprint
fingerprint() {
  {
    echo "build_msgs v1"
    "$PY" -c 'import sys; print(sys.version)'
    sha256sum "$REQS_ROS" "${BASH_SOURCE[0]}" | awk '{print $1}'
    (cd "$PKG_SRC" && find . -type f ! -name '*.md' ! -name '*~' -print0 \
      | LC_ALL=C sort -z | xargs -0 sha256sum)
  } | sha256sum | awk '{print $1}'
}
FP="$(fingerprint)"

if [[ $FORCE == 0 && -f "$STAMP" && "$(cat "$STAMP")" == "$FP" ]]; then
  if out="$(import_check)"; then
    step "activeclass_msgs is up to date in $VENV (nothing to do)"
    exit 0
  fi
  step "stamp matches but import fails, rebuilding:"$'\n'"$out"
fi

# A failed or interrupted attempt below must not leave a valid stamp behind.
rm -f -- "$STAMP"

# ------------------------------------------------------------- prerequisites
PYVER="$("$PY" -c 'import sys; print("%d.%d" % sys.version_info[:2])')"
[[ "$PYVER" == "3.11" ]] \
  || die "the ROS 2 kilted wheels are cp311 only, but $PY is Python $PYVER"

command -v cmake >/dev/null \
  || die "cmake not found (Debian: apt-get install cmake; >= 3.20 needed)"
CMAKE_VER="$(cmake --version | awk 'NR==1{print $3}')"
if ! printf '3.20\n%s\n' "$CMAKE_VER" | sort -V -C; then
  die "cmake $CMAKE_VER is too old, need >= 3.20"
fi
command -v make >/dev/null || die "make not found (Debian: apt-get install make)"
CC_BIN="${CC:-$(command -v cc || command -v gcc || true)}"
CXX_BIN="${CXX:-$(command -v c++ || command -v g++ || true)}"
[[ -n "$CC_BIN" ]] || die "no C compiler found (Debian: apt-get install gcc)"
[[ -n "$CXX_BIN" ]] || die "no C++ compiler found (Debian: apt-get install g++)"

PY_INC="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')"
[[ -f "$PY_INC/Python.h" ]] || die "Python headers missing ($PY_INC/Python.h);" \
  "for Debian's python3.11: apt-get install python3.11-dev"

# ------------------------------------------------------------ ROS wheels (pip)
# Files of the previous install (to drop before re-installing, e.g. the
# generated code of a removed .msg).
OLD_MANIFEST="$(cat "$BUILD_DIR/install_manifest.txt" 2>/dev/null || true)"
# A build tree configured from another checkout or compiler cannot be reused.
CACHE="$BUILD_DIR/CMakeCache.txt"
cache_get() { sed -n "s/^$1:[A-Z]*=//p" "$CACHE" | head -n 1; }
if [[ -f "$CACHE" ]] && ! [[ "$(cache_get CMAKE_HOME_DIRECTORY)" == "$PKG_SRC" \
  && "$(cache_get CMAKE_C_COMPILER)" == "$CC_BIN" \
  && "$(cache_get CMAKE_CXX_COMPILER)" == "$CXX_BIN" ]]; then
  step "build tree $BUILD_DIR is from another source dir/compiler: starting afresh"
  rm -rf -- "$BUILD_DIR"
fi
mkdir -p "$BUILD_DIR"
: >"$LOG"

# Constraints: the project's pins (requirements.txt), except that a numpy that
# is already installed in the venv is held at its installed version, so this
# script never upgrades/downgrades numpy.
CONSTRAINTS="$BUILD_DIR/constraints.txt"
NUMPY_BEFORE="$("$PY" -c 'import importlib.metadata as m; print(m.version("numpy"))' 2>/dev/null || true)"
{
  if [[ -f "$REQS_MAIN" ]]; then
    if [[ -n "$NUMPY_BEFORE" ]]; then
      grep -v -i -E '^[[:space:]]*numpy([^a-z0-9_.-]|$)' "$REQS_MAIN" || true
    else
      cat "$REQS_MAIN"
    fi
  fi
  [[ -z "$NUMPY_BEFORE" ]] || echo "numpy==$NUMPY_BEFORE"
} >"$CONSTRAINTS"

step "installing ROS 2 wheels from requirements-ros.txt into $VENV"
if ! "$PY" -m pip install --disable-pip-version-check -q \
  -r "$REQS_ROS" -c "$CONSTRAINTS" >>"$LOG" 2>&1; then
  tail -n 40 "$LOG" >&2
  die "pip install -r requirements-ros.txt failed (full log: $LOG)." \
    "If the conflict is about numpy, a ROS wheel wants another numpy than the" \
    "one installed ($NUMPY_BEFORE); this script will not change it."
fi
NUMPY_AFTER="$("$PY" -c 'import importlib.metadata as m; print(m.version("numpy"))')"
if [[ -n "$NUMPY_BEFORE" && "$NUMPY_BEFORE" != "$NUMPY_AFTER" ]]; then
  die "numpy changed from $NUMPY_BEFORE to $NUMPY_AFTER during pip install (should not happen)"
fi

# ----------------------------------------------------- configure/build/install
# The wheels install a normal ROS prefix (share/, lib/, include/) into the venv.
build_env=("${clean_env[@]}" "VIRTUAL_ENV=$VENV" "PATH=$VENV/bin:$PATH"
  "AMENT_PREFIX_PATH=$VENV" "CMAKE_PREFIX_PATH=$VENV")

run_logged() {
  local what="$1"
  shift
  echo "+ $*" >>"$LOG"
  if ! "${build_env[@]}" "$@" >>"$LOG" 2>&1; then
    tail -n 40 "$LOG" >&2
    die "$what failed (full log: $LOG)"
  fi
}

JOBS="$(nproc 2>/dev/null || echo 2)"
t0=$SECONDS
step "configuring activeclass_msgs (build dir $BUILD_DIR)"
run_logged "cmake configure" cmake -S "$PKG_SRC" -B "$BUILD_DIR" \
  -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_INSTALL_PREFIX="$VENV" \
  -DCMAKE_PREFIX_PATH="$VENV" \
  -DPython3_EXECUTABLE="$PY" \
  -DPython3_FIND_VIRTUALENV=ONLY \
  -DCMAKE_C_COMPILER="$CC_BIN" \
  -DCMAKE_CXX_COMPILER="$CXX_BIN" \
  -DBUILD_TESTING=OFF
step "building ($JOBS jobs)"
run_logged "build" cmake --build "$BUILD_DIR" --parallel "$JOBS"
step "installing into $VENV"
# Drop files of the previous install (e.g. of a removed .msg) first.
if [[ -n "$OLD_MANIFEST" ]]; then
  while IFS= read -r f; do
    if [[ "$f" == "$VENV"/* ]]; then rm -f -- "$f"; fi
  done <<<"$OLD_MANIFEST"
fi
run_logged "install" cmake --install "$BUILD_DIR"
step "build+install took $((SECONDS - t0)) s"

if ! out="$(import_check)"; then
  echo "$out" >&2
  die "activeclass_msgs was installed but importing it (or the standard messages) fails in $VENV"
fi
mkdir -p "$(dirname "$STAMP")"
echo "$FP" >"$STAMP"
step "OK: activeclass_msgs installed into $VENV"
