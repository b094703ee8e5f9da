#!/usr/bin/env bash
# Build the repository as a ROS 2 colcon workspace against the venv's ROS 2 wheels:
# caterpillar_msgs (ament_cmake + rosidl) and the three ament_python packages.
#
#   scripts/colcon_build.sh [WORKSPACE]      # default ./colcon_ws: WORKSPACE/{build,install,log}
#   source WORKSPACE/install/local_setup.bash   # then the installed packages come first
#
# Needs `make setup` first (the venv, its ROS wheels with their CMake exports repointed,
# and colcon from requirements.txt). The Makefile's own build (cmake + editable pip
# installs into the venv) stays the set-up; this is the second, colcon path (README, "colcon").
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ws="$(mkdir -p "${1:-${root}/colcon_ws}" && cd "${1:-${root}/colcon_ws}" && pwd)"
venv="${CATERPILLAR_VENV:-${root}/.venv}"
cd "${root}"
exec "${root}/scripts/env.sh" colcon --log-base "${ws}/log" build \
    --paths caterpillar_msgs plant_sim segment_controller caterpillar_bringup \
    --build-base "${ws}/build" --install-base "${ws}/install" \
    --event-handlers console_direct- console_stderr- \
    --cmake-args -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="${venv}" \
        -DPython3_EXECUTABLE="${venv}/bin/python" -DPython3_FIND_VIRTUALENV=ONLY
