#!/usr/bin/env bash
# Idempotent setup: system packages (when missing), the venv at .venv with requirements.txt.
# A second run with nothing changed installs nothing (the stamp records the requirements hash).
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=${SCANBOT_VENV:-.venv}
PYTHON=${PYTHON:-}
if [ -z "$PYTHON" ]; then
  for p in python3.11 python3; do
    if command -v "$p" >/dev/null && "$p" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
      PYTHON=$p; break
    fi
  done
fi
[ -n "$PYTHON" ] || { echo "setup: Python 3.11 is required (set PYTHON=/path/to/python3.11)" >&2; exit 1; }

# --- system packages: open3d needs libusb-1.0 at import time
need_apt=()
ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0' || need_apt+=(libusb-1.0-0)
# the interface package (src/tf2_msgs) compiles a Python C extension: Python.h
"$PYTHON" -c 'import sysconfig, os, sys; sys.exit(not os.path.isfile(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
  || need_apt+=("python$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')-dev")
command -v cmake >/dev/null || need_apt+=(cmake)
command -v g++ >/dev/null || need_apt+=(g++)
command -v make >/dev/null || need_apt+=(make)
if [ ${#need_apt[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  echo "setup: installing system packages: ${need_apt[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

# --- the venv
want=$(cat requirements.txt scripts/setup.sh | sha256sum | cut -d' ' -f1)
stamp="$VENV/.scanbot-requirements"
if [ -x "$VENV/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
  exit 0
fi
[ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
echo "setup: installing Python packages into $VENV (first run takes a few minutes)"
mkdir -p log
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r requirements.txt \
  > log/setup_pip.txt 2>&1 || { grep -v "^WARNING: Location" log/setup_pip.txt >&2; exit 1; }
"$VENV/bin/python" -c "import rclpy, open3d, torch, pybullet, kiss_icp, rosbags, mcap_ros2" \
  || { echo "setup: the installed packages do not import" >&2; exit 1; }
# the ROS wheels' CMake files name their build container's Python/numpy headers: fix them
"$VENV/bin/python" scripts/fix_ros_cmake.py "$VENV"
echo "$want" > "$stamp"
