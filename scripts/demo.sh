#!/usr/bin/env bash
# Runs the main job: installs the project into .venv (created if absent) and runs it.
set -euo pipefail

repo=$(cd -- "$(dirname -- "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"

venv="$repo/.venv"
if [ ! -x "$venv/bin/python" ]; then
    "${PYTHON:-python3}" -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --upgrade pip
fi
# A build directory left by an earlier build could put stale files into the wheel.
rm -rf build
"$venv/bin/python" -m pip install --quiet .

export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
AMENT_PREFIX_PATH=$("$venv/bin/python" -c 'import sys; print(sys.prefix)')
export AMENT_PREFIX_PATH

exec "$venv/bin/gyro-errors" demo "$@"
