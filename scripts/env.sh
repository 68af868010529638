# shellcheck shell=bash
# Source this file (bash) in every shell that runs project commands or `ros2`: it puts the
# project's venv, ROS 2 and the built workspace on the environment.
#   source scripts/env.sh
# Works with the PyPI wheels in .venv (default) or a system ROS 2 Jazzy in /opt/ros/jazzy (which
# it sources first, unless WAREHOUSE_HELP_USE_WHEELS is set). Sets WAREHOUSE_HELP_ROOT and, unless
# already set, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; leaves ROS_DOMAIN_ID alone (default 0).
# Not `set -u` safe (ROS's setup files read unset variables): `set +u` around it.
_wh_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ -f /opt/ros/jazzy/setup.bash ] && [ -z "${WAREHOUSE_HELP_USE_WHEELS:-}" ]; then
  # shellcheck disable=SC1091
  source /opt/ros/jazzy/setup.bash
fi
if [ -f "$_wh_root/.venv/bin/activate" ]; then
  # shellcheck disable=SC1091
  source "$_wh_root/.venv/bin/activate"
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
  case ":${CMAKE_PREFIX_PATH:-}:" in
    *":$VIRTUAL_ENV:"*) ;;
    *) export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}" ;;
  esac
fi
if [ -z "${_WH_IN_SETUP:-}" ] && { [ ! -f "$_wh_root/.venv/bin/activate" ] \
    || [ ! -f "$_wh_root/ros2_ws/install/local_setup.bash" ]; }; then
  echo "env.sh: run scripts/setup.sh first (no .venv or no ros2_ws/install)" >&2
fi
if [ -f "$_wh_root/ros2_ws/install/local_setup.bash" ]; then
  # shellcheck disable=SC1091
  source "$_wh_root/ros2_ws/install/local_setup.bash"
fi
# A workspace built by another colcon (e.g. apt's, on /usr/bin/python3) starts its nodes outside
# the venv; scripts/setup.sh builds with the venv's Python and rebuilds such a workspace.
_wh_probe="$_wh_root/ros2_ws/install/stl_planner/lib/stl_planner/planner_node"
if [ -f "$_wh_probe" ] && [ -f "$_wh_root/.venv/bin/python" ] \
    && [ "$(head -n 1 "$_wh_probe")" != "#!$_wh_root/.venv/bin/python" ]; then
  echo "env.sh: ros2_ws was built outside the venv (its nodes would miss pyomo, highspy, OpenCV):" \
    "run scripts/setup.sh" >&2
fi
unset _wh_probe
export WAREHOUSE_HELP_ROOT="$_wh_root"
# Keep DDS traffic of this project on this machine unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
unset _wh_root
