"""The layers (docs/architecture.md) hold: core < runs < ros < commands < cli, and only ros talks ROS 2.

import-linter checks the contract in pyproject.toml over every import, those inside functions too.
The second test breaks the rule on purpose in a copy of the package and expects the check to fail.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LINT = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command as c; "
        "sys.exit(c.main(standalone_mode=False) or 0)"]


def _lint(root: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(root))
    return subprocess.run([*LINT, "--no-cache"], cwd=root, env=env, capture_output=True, text=True, timeout=300)


def test_the_layer_contract_holds():
    out = _lint(ROOT)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert "2 kept, 0 broken" in out.stdout


def test_the_check_fails_on_an_import_that_breaks_a_layer(tmp_path):
    shutil.copytree(ROOT / "cugro_ros", tmp_path / "cugro_ros", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    tasks = tmp_path / "cugro_ros" / "core" / "tasks.py"
    tasks.write_text(tasks.read_text() + "\n\ndef _wrong():\n    from cugro_ros.runs import trainer  # noqa\n")
    metrics = tmp_path / "cugro_ros" / "core" / "evaluation" / "metrics.py"
    metrics.write_text(metrics.read_text() + "\n\ndef _also_wrong():\n    import rclpy  # noqa\n")
    out = _lint(tmp_path)
    assert out.returncode != 0
    assert "cugro_ros.core.tasks -> cugro_ros.runs.trainer" in out.stdout
    assert "cugro_ros.core.evaluation.metrics -> rclpy" in out.stdout
