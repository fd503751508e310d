#!/usr/bin/env bash
# The main job (for now): a short 3-task HalfCheetah-Vel sequence, simulated by the `simulator`
# node and collected by the `collector` node (a TD3 agent trained from scratch per task, in
# lockstep over ROS 2 topics) into one MCAP dataset per task under runs/<time>/datasets/.
# Set-up (venv, pinned dependencies, colcon build) comes first; a few minutes in all.
# Extra arguments go to `cugro collect` (e.g. --profile cpu, --tasks 5, --transport inprocess).
set -euo pipefail
# shellcheck disable=SC1091
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$CUGRO_ROOT"
out="runs/$(date +%Y%m%d-%H%M%S)/datasets"
# `cugro collect --transport ros` keeps DDS on loopback and claims a ROS_DOMAIN_ID of its own
# (cugro_ros.ros_env.isolate_ros_env; an exported ROS_DOMAIN_ID is kept) for both nodes.
exec python -m cugro_ros.cli collect --family halfcheetah_vel --tasks 3 --profile demo --transport ros \
  --out "$out" "$@"
