"""`. scripts/setup.sh` in a user's shell: the environment arrives, the shell's own options stay as they were
(a leaked `set -e` closes an interactive shell at its next failing command), and a failed step returns 1
instead of exiting the caller. Run by bash as a user's shell would source it, not by the test harness."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETUP = ROOT / "scripts" / "setup.sh"

# The caller records its options before and after, then runs a failing command and goes on.
CALLER = """
before="$(set +o) $-"
. "$SETUP" > "$LOG" 2>&1
status=$?
after="$(set +o) $-"
[ "$before" = "$after" ] && echo "options unchanged" || echo "options changed: $before -> $after"
false
echo "alive, setup status $status"
echo "range=${ROS_AUTOMATIC_DISCOVERY_RANGE:-unset}"
command -v cugro || echo "cugro not on PATH"
"""


def _source(tmp_path: Path, **env: str) -> tuple[str, str]:
    log = tmp_path / "setup.log"
    full = {**os.environ, "SETUP": str(SETUP), "LOG": str(log), **env}
    full.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)   # setup.sh must set it itself
    out = subprocess.run(["bash", "--norc", "--noprofile", "-c", CALLER], env=full, cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    return out.stdout, log.read_text()


def test_sourcing_sets_the_environment_and_leaves_the_shell_options(tmp_path):
    stdout, log = _source(tmp_path)
    assert "options unchanged" in stdout, stdout
    assert "alive, setup status 0" in stdout, (stdout, log)
    assert "range=LOCALHOST" in stdout
    assert str(ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros" / "cugro") in stdout
    assert "[setup] ready:" in log


def test_a_failed_step_returns_1_and_the_caller_goes_on(tmp_path):
    stdout, log = _source(tmp_path, PYTHON=str(tmp_path / "no-such-python"), CUGRO_VENV=str(tmp_path / "venv"))
    assert "options unchanged" in stdout, stdout
    assert "alive, setup status 1" in stdout, (stdout, log)
    assert "[setup] failed" in log
    assert not (tmp_path / "venv" / "bin" / "python").exists()
