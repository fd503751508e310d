#!/usr/bin/env bash
# The whole test suite on a fresh machine: set-up (venv, pinned deps, colcon build), lint, pytest.
set -euo pipefail
# shellcheck disable=SC1091
. "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
cd "$CUGRO_ROOT"
# Each test session claims its own ROS_DOMAIN_ID in test/conftest.py.
python -m pytest -q "$@"
