#!/usr/bin/env bash
# Container entry point: ROS 2 Jazzy, the project's venv and the built workspace, then the command
# (exec'd, so it receives the init process's signals directly).
set -e
set +u
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
# shellcheck disable=SC1091
source /ws/scripts/env.sh
set -u
exec "$@"
