#!/usr/bin/env bash
# The image's entry point: ROS 2 Jazzy and the multicam workspace on the path, then the
# command. DDS stays inside the container's network namespace unless the caller sets
# ROS_AUTOMATIC_DISCOVERY_RANGE otherwise.
set -eo pipefail
# shellcheck disable=SC1091
source /opt/ros/jazzy/setup.bash
# shellcheck disable=SC1091
source /opt/multicam/ros2_ws/install/setup.bash
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
exec "$@"
