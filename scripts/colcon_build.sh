#!/usr/bin/env bash
# colcon build of the workspace, with the environment the interface package (src/tf2_msgs)
# needs: CMake finds ament_cmake, the rosidl generators and geometry_msgs in the venv. When a
# ROS install on AMENT_PREFIX_PATH already has tf2_msgs (a full ROS), the workspace copy is
# skipped so it never shadows the real one. Arguments go to `colcon build`.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=$(cd "${SCANBOT_VENV:-.venv}" && pwd)
skip=()
IFS=: read -ra prefixes <<< "${AMENT_PREFIX_PATH:-}"
for p in "${prefixes[@]}"; do
  case "$p" in "$PWD"/install*|"$VENV"|"") continue ;; esac
  if [ -f "$p/share/tf2_msgs/package.xml" ]; then
    echo "build: using the system's tf2_msgs ($p); the workspace copy is skipped"
    skip=(--packages-skip tf2_msgs)
    break
  fi
done
export CMAKE_PREFIX_PATH="$VENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
exec colcon --log-base log build "${skip[@]}" "$@"
