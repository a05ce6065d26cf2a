#!/usr/bin/env bash
# Build a ROS 2 interface package (default: msg_specs/mce_irl_interfaces; also
# composition_interfaces for the launch stack, scripts/install_ros_tools.sh) with plain CMake and
# install it into the project's venv (ROS 2 Jazzy from PyPI wheels).
#
# Applies the workarounds from shared/notes/ros2-jazzy-from-pypi.md:
#   1. AMENT_PREFIX_PATH=$VENV (else "No 'rosidl_typesupport_c' found").
#   2. The wheels' exported .cmake files carry the wheel build machine's include paths
#      (/opt/python/cp311-cp311/...): rewrite them to this venv's Python and numpy include dirs.
#   3. Build with plain cmake, install prefix = the venv.
#
# Usage: scripts/build_interfaces.sh [VENV_DIR [PACKAGE_DIR]]
#        (defaults: <repo>/.venv, <repo>/msg_specs/mce_irl_interfaces; PACKAGE_DIR holds the
#        package's CMakeLists.txt, package.xml and msg/ srv/ action/ files)
# Env:   FORCE=1 rebuild even if the installed build matches the sources.
#        JOBS=N  parallel build jobs (default 2).
# Idempotent: re-running is safe; it is a no-op when sources have not changed.
set -euo pipefail

die() { echo "build_interfaces.sh: ERROR: $*" >&2; exit 1; }
log() { echo "build_interfaces.sh: $*"; }

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${1:-${VENV:-$REPO/.venv}}"
VENV="$(cd "$VENV" 2>/dev/null && pwd)" || die "venv '$VENV' not found (create it with 'make venv')"
PKG="${2:-$REPO/msg_specs/mce_irl_interfaces}"
PKG="$(cd "$PKG" 2>/dev/null && pwd)" || die "interface package '${2:-}' not found"
NAME="$(sed -n 's:.*<name>\([^<]*\)</name>.*:\1:p' "$PKG/package.xml" 2>/dev/null | head -1)"
[ -n "$NAME" ] || die "no <name> in $PKG/package.xml"
BUILD="$REPO/build/$NAME"
# another venv than the checkout's own builds in its own folder (no CMake cache shared between them)
[ "$VENV" = "$REPO/.venv" ] || BUILD="$REPO/build/venv-$(echo "$VENV" | sha256sum | cut -c1-8)/$NAME"
JOBS="${JOBS:-2}"
PY="$VENV/bin/python"

[ -x "$PY" ] || die "$PY not found or not executable"
[ -f "$PKG/CMakeLists.txt" ] || die "interface package not found at $PKG"
command -v cmake >/dev/null || die "cmake not found (Debian: apt-get install cmake)"
command -v c++ >/dev/null || command -v g++ >/dev/null || die "no C++ compiler found (Debian: apt-get install g++)"

export VIRTUAL_ENV="$VENV"
export PATH="$VENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"

[ -f "$VENV/share/rosidl_default_generators/cmake/rosidl_default_generatorsConfig.cmake" ] \
  || die "rosidl_default_generators is not installed in $VENV; install the interface-build wheels (see requirements-ros.txt / 'make venv')"
[ -d "$VENV/share/std_msgs" ] || die "std_msgs not installed in $VENV (pip install ros-jazzy-common-interfaces)"

# --- workaround 2: rewrite stale include paths in the wheels' exported .cmake files (idempotent) ---
PY_INC="$("$PY" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')" \
  || die "could not query the venv's Python include dir"
NP_INC="$("$PY" -c 'import numpy; print(numpy.get_include())')" \
  || die "numpy is not importable in $VENV"
[ -f "$PY_INC/Python.h" ] || die "Python.h not found in $PY_INC (install the Python development headers)"
[ -d "$NP_INC/numpy" ] || die "numpy headers not found in $NP_INC"

mapfile -t STALE < <(grep -rl --include='*.cmake' '/opt/python/cp311-cp311' "$VENV/share" 2>/dev/null || true)
if [ "${#STALE[@]}" -gt 0 ]; then
  log "rewriting build-machine include paths in ${#STALE[@]} .cmake files"
  # numpy's dir first: it lives under the python prefix.
  sed -i \
    -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#${NP_INC}#g" \
    -e "s#/opt/python/cp311-cp311/include/python3.11#${PY_INC}#g" \
    "${STALE[@]}"
  if grep -rl --include='*.cmake' '/opt/python/cp311-cp311' "$VENV/share" >/dev/null 2>&1; then
    die "some .cmake files still reference /opt/python/cp311-cp311 after the rewrite: $(grep -rl --include='*.cmake' '/opt/python/cp311-cp311' "$VENV/share" | head -3)"
  fi
else
  log ".cmake include paths already point at this venv"
fi

# --- skip if the installed build matches the sources ---
SRC_HASH="$( (cd "$PKG" && find . -type f \( -name '*.msg' -o -name '*.srv' -o -name '*.action' -o -name 'CMakeLists.txt' -o -name 'package.xml' \) -print0 \
             | sort -z | xargs -0 sha256sum; echo "$VENV") | sha256sum | cut -d' ' -f1)"
STAMP="$VENV/share/$NAME/.mce_irl_build_hash"
# The interface kinds the package defines (msg srv action), each must import after the build.
KINDS="$(for k in msg srv action; do if [ -d "$PKG/$k" ]; then printf '%s ' "$k"; fi; done)"
imports_ok() {
  "$PY" -c 'import importlib, sys
for k in sys.argv[2:]:
    importlib.import_module(sys.argv[1] + "." + k)' "$NAME" $KINDS >/dev/null 2>&1
}
if [ "${FORCE:-0}" != 1 ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$SRC_HASH" ] && imports_ok; then
  log "$NAME is up to date in $VENV (FORCE=1 to rebuild)"
  exit 0
fi

# --- workaround 3: plain cmake build + install into the venv ---
mkdir -p "$BUILD"
log "configuring $PKG -> $BUILD"
cmake -S "$PKG" -B "$BUILD" \
  -DCMAKE_INSTALL_PREFIX="$VENV" \
  -DCMAKE_PREFIX_PATH="$VENV" \
  -DBUILD_TESTING=OFF \
  -DPython3_EXECUTABLE="$PY" \
  -DPYTHON_EXECUTABLE="$PY" \
  > "$BUILD.configure.log" 2>&1 || { tail -40 "$BUILD.configure.log" >&2; die "cmake configure failed (full log: $BUILD.configure.log)"; }
log "building (-j$JOBS)"
cmake --build "$BUILD" -j"$JOBS" > "$BUILD.build.log" 2>&1 \
  || { tail -40 "$BUILD.build.log" >&2; die "cmake build failed (full log: $BUILD.build.log)"; }
log "installing into $VENV"
cmake --install "$BUILD" > "$BUILD.install.log" 2>&1 \
  || { tail -40 "$BUILD.install.log" >&2; die "cmake install failed (full log: $BUILD.install.log)"; }

# --- check that the interfaces import (this also exercises the compiled typesupport) ---
imports_ok || die "$NAME was installed but its $KINDS modules do not import"
if [ "$NAME" = mce_irl_interfaces ]; then
"$PY" - <<'PYEOF' || die "mce_irl_interfaces was installed but does not import (see above)"
from mce_irl_interfaces.msg import Action, EpisodeEvent, Observation, RewardEstimate, RewardModel, Transition
from mce_irl_interfaces.srv import Reset
from rclpy.serialization import serialize_message, deserialize_message
t = Transition(state=[1.0, 2.0], action=[0.5], next_state=[1.5, 2.0], reward=float("nan"))
assert deserialize_message(serialize_message(t), Transition).state.tolist() == [1.0, 2.0]
assert EpisodeEvent.TRUNCATED == 2
PYEOF
fi
echo "$SRC_HASH" > "$STAMP"
log "OK: $NAME installed into $VENV"
