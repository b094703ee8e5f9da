#!/usr/bin/env bash
# The one place that sets this repository's run-time environment.
#
#   source scripts/env.sh            # in an interactive bash shell
#   scripts/env.sh CMD [ARGS...]     # run one command in the environment (exec)
#   scripts/env.sh                   # print what it sets
#
# How the environment works (see also `make setup`):
# - Everything lives in the repository's virtual environment (.venv, Python 3.11):
#   the ROS 2 Jazzy wheels from PyPI, and caterpillar_msgs, which `make setup`
#   builds with cmake and installs with CMAKE_INSTALL_PREFIX=.venv, i.e. into the
#   same prefix as the wheels' own message packages (.venv/lib/lib*.so,
#   .venv/lib/python3.11/site-packages/caterpillar_msgs, .venv/share/ament_index).
# - The ros-wheels-bootstrapper .pth file re-executes every .venv python start with
#   LD_LIBRARY_PATH = .venv/lib + the wheels' *.libs folders, so the generated
#   typesupport libraries are found with no variable set by us: `.venv/bin/python
#   -c "import caterpillar_msgs.msg"` and the console scripts in .venv/bin work as
#   they are. A small .venv/.../caterpillar_venv.pth (written by `make setup`)
#   defaults AMENT_PREFIX_PATH to the venv for ament_index lookups.
# So this file only sets policy and convenience, not library paths:
#   PATH                 .venv/bin first (python, pytest, caterpillar, ...)
#   VIRTUAL_ENV          the venv
#   AMENT_PREFIX_PATH    the venv first (ament index: packages, share/ dirs, typesupports)
#   ROS_AUTOMATIC_DISCOVERY_RANGE  LOCALHOST unless already set: DDS stays on this host
#   ROS_LOG_DIR          ./log unless already set (ignored by git), not ~/.ros/log
#   ROS_PYTHON_CHECK_FIELDS  1 unless already set: generated messages check field types
#                        and reject misspelt constructor keywords (Jazzy's default is
#                        off, which silently drops a misspelt keyword)
# RMW_IMPLEMENTATION is left alone: the only RMW installed is rmw_fastrtps_cpp, the
# Jazzy default. CATERPILLAR_VENV overrides the venv location.

_caterpillar_env_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
_caterpillar_venv="${CATERPILLAR_VENV:-${_caterpillar_env_root}/.venv}"

# prepend DIR to the colon list in variable NAME unless it is already there
_caterpillar_prepend() {
    local name="$1" dir="$2" cur
    cur="${!name:-}"
    case ":${cur}:" in
        *":${dir}:"*) ;;
        *) export "${name}=${dir}${cur:+:${cur}}" ;;
    esac
}

export VIRTUAL_ENV="${_caterpillar_venv}"
_caterpillar_prepend PATH "${_caterpillar_venv}/bin"
_caterpillar_prepend AMENT_PREFIX_PATH "${_caterpillar_venv}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export ROS_LOG_DIR="${ROS_LOG_DIR:-${_caterpillar_env_root}/log}"
export ROS_PYTHON_CHECK_FIELDS="${ROS_PYTHON_CHECK_FIELDS:-1}"
export CATERPILLAR_ROOT="${_caterpillar_env_root}"

unset -f _caterpillar_prepend
unset _caterpillar_env_root _caterpillar_venv

if [[ "${BASH_SOURCE[0]}" == "$0" ]]; then
    # executed, not sourced
    if [[ $# -gt 0 ]]; then
        exec "$@"
    fi
    for v in VIRTUAL_ENV PATH AMENT_PREFIX_PATH ROS_AUTOMATIC_DISCOVERY_RANGE ROS_LOG_DIR ROS_PYTHON_CHECK_FIELDS CATERPILLAR_ROOT; do
        printf '%s=%s\n' "$v" "${!v}"
    done
fi
