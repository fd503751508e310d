#!/usr/bin/env bash
# The whole test suite on a fresh machine: set-up (venv, pinned deps, colcon build), lint, pytest.
set -euo pipefail
# shellcheck disable=SC1091
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$CUGRO_ROOT"
# The standard ROS 2 tools (ros2 launch / run / topic / param / service, launch_testing) for the tests
# that drive the nodes as a ROS user does. A machine without apt ROS may carry them as the kit
# ../shared/ros-tools/ beside the checkout ($CUGRO_ROS_TOOLS names another place; /work/shared is where
# a clone elsewhere on this project's machines finds it): installed into the venv once per kit version,
# as the requirements are. Without the kit and without ROS those tests skip, saying why.
ros_tools=""
for candidate in ${CUGRO_ROS_TOOLS:+"$CUGRO_ROS_TOOLS"} "$CUGRO_ROOT/../shared/ros-tools" /work/shared/ros-tools; do
  if [ -f "$candidate/install.sh" ]; then ros_tools="$candidate"; break; fi
done
if [ -z "${ROS_DISTRO:-}" ] && [ -n "$ros_tools" ]; then
  tools_stamp="$CUGRO_VENV/.cugro_ros_tools.sha256"
  tools_want="$(cd "$ros_tools" && cat install.sh && ls wheels)"
  tools_want="$(echo "$tools_want" | sha256sum | cut -d' ' -f1)"
  if [ "$(cat "$tools_stamp" 2>/dev/null)" != "$tools_want" ]; then
    echo "[test] installing the ROS 2 command-line tools from $ros_tools"
    bash "$ros_tools/install.sh" 2>>"$CUGRO_VENV/pip-install.log"
    echo "$tools_want" > "$tools_stamp"
  fi
fi
# Each test session claims its own ROS_DOMAIN_ID in test/conftest.py.
python -m pytest -q -rs "$@"   # -rs: every skipped test says why
