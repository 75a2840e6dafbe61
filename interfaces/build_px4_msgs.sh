#!/usr/bin/env bash
# Build the vendored px4_msgs interface package (interfaces/px4_msgs) into the venv with the
# PyPI ROS packages (requirements-build.txt), unless an importable px4_msgs exists outside it
# (a ROS 2 machine with PX4's own package sourced: that one is used).
# Usage: interfaces/build_px4_msgs.sh VENV
set -eo pipefail
VENV="$(cd "${1:?usage: $0 VENV}" && pwd)"
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="$VENV/bin/python"

found="$("$PY" -c 'import px4_msgs.msg, os; print(os.path.dirname(px4_msgs.__file__))' 2>/dev/null || true)"
if [[ -n "$found" && "$found" != "$VENV"/* ]]; then
  echo "px4_msgs: using the installed package at $found (not building interfaces/px4_msgs)"
  exit 0
fi

# The wheels put nothing on the ament/CMake search paths; the venv is the prefix.
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export PATH="$VENV/bin:$PATH"
BUILD="$ROOT/build/px4_msgs"
start=$(date +%s)
"$VENV/bin/colcon" --log-base "$BUILD/log" build \
  --base-paths "$ROOT/interfaces/px4_msgs" --build-base "$BUILD/build" \
  --install-base "$VENV" --merge-install \
  --event-handlers console_direct- console_start_end+ \
  --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$PY" -DCMAKE_BUILD_TYPE=Release
"$PY" -c 'import px4_msgs.msg as m; m.VehicleRatesSetpoint()' \
  || { echo "error: px4_msgs was built but does not import" >&2; exit 1; }
echo "px4_msgs: built into $VENV in $(( $(date +%s) - start )) s"
