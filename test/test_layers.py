"""The layers (docs/architecture.md) hold: core < runs < ros < commands < cli, and only ros talks ROS 2;
in core, the three projects (cugro, gac, pump_turbine) sit on the shared pieces and import none of each
other; no package has an import cycle among its children.

import-linter checks the contracts in pyproject.toml over every import, those inside functions too.
The other tests break each rule on purpose in a copy of the package and expect the check to fail.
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
    assert "5 kept, 0 broken" in out.stdout


def _copy_with(tmp_path: Path, imports: dict[str, str]) -> Path:
    """A copy of the package in which each module (a path under cugro_ros/) also imports, in a function,
    the module named beside it."""
    shutil.copytree(ROOT / "cugro_ros", tmp_path / "cugro_ros", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    for i, (path, module) in enumerate(imports.items()):
        file = tmp_path / "cugro_ros" / path
        file.write_text(file.read_text() + f"\n\ndef _wrong_{i}():\n    import {module}  # noqa\n")
    return tmp_path


def test_the_check_fails_on_an_import_that_breaks_a_layer(tmp_path):
    out = _lint(_copy_with(tmp_path, {"core/tasks.py": "cugro_ros.runs.trainer",
                                      "core/evaluation/metrics.py": "rclpy"}))
    assert out.returncode != 0
    assert "cugro_ros.core.tasks -> cugro_ros.runs.trainer" in out.stdout
    assert "cugro_ros.core.evaluation.metrics -> rclpy" in out.stdout


def test_the_check_fails_on_a_shared_module_importing_a_project_a_project_another_or_a_cycle(tmp_path):
    out = _lint(_copy_with(tmp_path, {"core/metrics.py": "cugro_ros.core.cugro.policy",
                                      "core/gac/agent.py": "cugro_ros.core.pump_turbine.plant",
                                      "core/cugro/replay.py": "cugro_ros.core.cugro.learner"}))
    assert out.returncode != 0
    assert "2 kept, 3 broken" in out.stdout
    assert "cugro_ros.core.metrics -> cugro_ros.core.cugro.policy" in out.stdout                 # shared -> project
    assert "cugro_ros.core.gac.agent -> cugro_ros.core.pump_turbine.plant" in out.stdout        # project -> project
    assert "No cycles are allowed in cugro_ros.core.cugro." in out.stdout                        # replay <-> learner
    assert ".replay -> .learner" in out.stdout
