#!/usr/bin/env bash
# Create (or reuse) the virtual environment, install the pinned dependencies and build the
# package with colcon, so that the `ros2 run` layout install/cugro_ros/lib/cugro_ros/<exe> exists.
# Source it (`. scripts/setup.sh`) to get the environment in your shell; the other scripts do.
# Idempotent: a second run only rebuilds the package.
# Sourced, it leaves the calling shell's options as they were (no `set -e` left in an interactive
# shell, where the next failing command would close it) and a failed step returns 1 instead of
# exiting the caller: the installation runs in a strict-mode subshell, and only the environment
# (venv, ROS, install prefix, PATH) is set in the calling shell.
CUGRO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
CUGRO_VENV="${CUGRO_VENV:-$CUGRO_ROOT/.venv}"
export CUGRO_ROOT CUGRO_VENV

# The venv, the system ROS 2 if there is one, and ament's index over the venv and our install prefix
# (the pip ROS wheels set nothing up). Nounset is off while ROS's setup files run, as they need.
_cugro_environment() {
  local nounset=; [[ $- == *u* ]] && nounset=1
  set +u
  # shellcheck disable=SC1091
  . "$CUGRO_VENV/bin/activate"
  if [ -f /opt/ros/jazzy/setup.bash ] && [ -z "${ROS_DISTRO:-}" ]; then
    # shellcheck disable=SC1091
    . /opt/ros/jazzy/setup.bash
  fi
  case ":${AMENT_PREFIX_PATH:-}:" in
    *":$CUGRO_ROOT/install/cugro_ros:"*) ;;
    *) export AMENT_PREFIX_PATH="$CUGRO_ROOT/install/cugro_ros:$CUGRO_VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
  esac
  [ -n "$nounset" ] && set -u
  return 0
}

# Not `if ! ( ... )`: bash ignores `set -e` inside a condition, subshells included. A caller that has
# `set -e` itself (scripts/test.sh) exits here on a failure, as it asked to.
(
set -euo pipefail
PYTHON="${PYTHON:-python3}"

if [ ! -x "$CUGRO_VENV/bin/python" ]; then
  echo "[setup] creating virtual environment $CUGRO_VENV"
  "$PYTHON" -m venv "$CUGRO_VENV"
fi
# shellcheck disable=SC1091
. "$CUGRO_VENV/bin/activate"

# Reinstall only when a requirements file changed (stamp = hash of the three files).
stamp="$CUGRO_VENV/.cugro_requirements.sha256"
want="$(cat "$CUGRO_ROOT/requirements.txt" "$CUGRO_ROOT/requirements-dev.txt" "$CUGRO_ROOT/requirements-ros.txt" \
  | sha256sum | cut -d' ' -f1)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "[setup] installing pinned dependencies (about a minute)"
  pip_log="$CUGRO_VENV/pip-install.log"
  pip_install() { python -m pip install "$@" >>"$pip_log" 2>&1 || { tail -40 "$pip_log"; exit 1; }; }
  # The runtime dependencies and the test/lint/build tools (colcon) in one resolve.
  pip_install -r "$CUGRO_ROOT/requirements.txt" -r "$CUGRO_ROOT/requirements-dev.txt"
  if [ -d /opt/ros/jazzy ] || [ -n "${ROS_DISTRO:-}" ]; then
    # A system ROS 2 is present: never put the pip ROS wheels on top of it.
    echo "[setup] ROS 2 found (${ROS_DISTRO:-/opt/ros/jazzy}): using it, not the pip ROS wheels"
  else
    pip_install -r "$CUGRO_ROOT/requirements-ros.txt"
  fi
  echo "$want" > "$stamp"
fi

_cugro_environment

echo "[setup] colcon build"
mkdir -p "$CUGRO_ROOT/log"
(cd "$CUGRO_ROOT" && colcon --log-base log build --symlink-install --base-paths "$CUGRO_ROOT" \
   --event-handlers console_cohesion- summary- >/dev/null 2>"$CUGRO_ROOT/log/colcon-stderr.txt" \
   || { cat "$CUGRO_ROOT/log/colcon-stderr.txt"; exit 1; })
)
if [ $? -ne 0 ]; then
  echo "[setup] failed (the output above says where)" >&2
  return 1 2>/dev/null || exit 1
fi

_cugro_environment
# What `source install/setup.bash` gives a ROS user: the package on PYTHONPATH, its prefix on
# AMENT_PREFIX_PATH. The executables of install/cugro_ros/lib/cugro_ros/ go on PATH for convenience.
_cugro_nounset=; [[ $- == *u* ]] && _cugro_nounset=1
set +u
# shellcheck disable=SC1091
. "$CUGRO_ROOT/install/local_setup.bash"
[ -n "$_cugro_nounset" ] && set -u
unset _cugro_nounset
export PATH="$CUGRO_ROOT/install/cugro_ros/lib/cugro_ros:$PATH"
# Nothing this project starts may multicast off the host (see cugro_ros/ros/env.py).
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
if _cugro_ready="$(python -c 'import torch, mujoco, rclpy; print("torch", torch.__version__, "mujoco", mujoco.__version__, "rclpy ok")')"; then
  echo "[setup] ready: $_cugro_ready"
  unset _cugro_ready
else
  echo "[setup] failed: torch, mujoco or rclpy does not import in $CUGRO_VENV" >&2
  return 1 2>/dev/null || exit 1
fi
