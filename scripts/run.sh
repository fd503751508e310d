#!/usr/bin/env bash
# The main job: the continual pipeline end to end (docs/pipeline.md). Three HalfCheetah-Vel tasks;
# for each, a TD3 agent learns from scratch while it collects data through the `simulator` node, the
# `recorder` writes the stream to an MCAP dataset, the `learner` learns CuGRO at the task switch, the
# `policy` node hot-reloads the checkpoint, and closed-loop episodes run over topics on every task
# seen so far. The score matrix is printed as it grows; runs/pipeline/default/<time>/ gets the
# datasets, checkpoints, node logs, results.json and PNG plots. Ctrl-C stops every node cleanly.
# Set-up (venv, pinned dependencies, colcon build) comes first. Extra arguments go to
# `cugro pipeline`, e.g. --config config/pipeline_quick.yaml (a few minutes) or --out DIR.
set -euo pipefail
# shellcheck disable=SC1091
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$CUGRO_ROOT"
# Discovery stays on loopback; `cugro pipeline` also claims a ROS_DOMAIN_ID of its own (an exported
# one is kept) before it starts any node (cugro_ros.ros.env.isolate_ros_env).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
exec python -m cugro_ros.cli pipeline --config config/pipeline_default.yaml "$@"
