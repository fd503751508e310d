"""Task families the suite does not ship, used as a lab would: a gymnasium env named only in a task
file, and a family a separate package adds through the `cugro_ros.task_families` entry point (an
installed distribution's entry_points.txt, found by importlib.metadata as pip leaves it). Both go
through the commands (`cugro tasks`, `collect`, `train`, `evaluate`) and through `cugro pipeline`:
collect, record, learn at the switch, serve and evaluate over topics, every node a process (a gymnasium
env named only in a task file goes through `cugro pipeline --task-file` in test_guides.py, as
docs/your-environment.md has it)."""

from __future__ import annotations

import json
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import yaml
from helpers import subprocess_env

from cugro_ros.core.data import read_dataset

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALLED = (ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros" / "learner").exists()
PROVIDER = ("package cugro-test-families 0.1 (entry point cugro_ros.task_families: heavy_pendulum = "
            "cugro_test_families:HEAVY_PENDULUM)")
PACKAGE = '''
import numpy as np
from gymnasium.envs.classic_control.pendulum import PendulumEnv


def make(g=10.0, mass=1.0):
    env = PendulumEnv(g=g)
    env.m = mass
    return env


def effort_reward(action, info, env_reward, params):
    return float(env_reward) - 0.1 * float(np.sum(np.square(action)))


HEAVY_PENDULUM = {
    "env_factory": "cugro_test_families:make",
    "reward": "cugro_test_families:effort_reward",
    "params": {"g": [2.0, 12.0], "mass": [0.5, 2.0]},
    "reference_tasks": [{"g": 9.81, "mass": 1.0}, {"g": 4.0, "mass": 1.5}],
    "description": "a pendulum of a given mass and gravity",
}
'''


@pytest.fixture(scope="module")
def family_package(tmp_path_factory) -> pathlib.Path:
    """A directory holding the package and its dist-info, as `pip install` leaves them in site-packages."""
    site = tmp_path_factory.mktemp("site")
    (site / "cugro_test_families").mkdir()
    (site / "cugro_test_families" / "__init__.py").write_text(PACKAGE)
    dist = site / "cugro_test_families-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: cugro-test-families\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[cugro_ros.task_families]\nheavy_pendulum = cugro_test_families:HEAVY_PENDULUM\n")
    return site


def _cugro(*args: str, cwd: pathlib.Path, site: pathlib.Path | None = None, timeout: float = 300):
    path = f"{ROOT}:{site}" if site else str(ROOT)
    return subprocess.run([sys.executable, "-m", "cugro_ros.cli", *args], cwd=cwd, capture_output=True, text=True,
                          env=subprocess_env(PYTHONPATH=path), timeout=timeout)


def _ok(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 0, f"{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    return result.stdout


def _pendulum_rewards(obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """Pendulum-v1's reward from the state before the step, minus the package's effort term."""
    theta, theta_dot, u = np.arctan2(obs[:, 1], obs[:, 0]), obs[:, 2], actions[:, 0]
    return -(theta ** 2 + 0.1 * theta_dot ** 2 + 0.001 * u ** 2) - 0.1 * u ** 2


def _assert_package_reward(dataset) -> None:
    """The package's reward, not the env's, is what was recorded (the env computes in float32)."""
    expected = _pendulum_rewards(dataset.obs, dataset.actions)
    np.testing.assert_allclose(dataset.rewards, expected, rtol=0, atol=1e-5)
    assert np.max(np.abs(dataset.rewards - (expected + 0.1 * dataset.actions[:, 0] ** 2))) > 1e-2


def test_a_packages_family_is_listed_collected_learned_and_evaluated(family_package, tmp_path):
    listing = _ok(_cugro("tasks", cwd=tmp_path, site=family_package))
    line = next(x for x in listing.splitlines() if x.startswith("heavy_pendulum"))
    assert "(env_factory)" in line and PROVIDER in line
    assert "heavy_pendulum" not in _ok(_cugro("tasks", cwd=tmp_path))           # not installed: not listed

    (tmp_path / "tasks.yaml").write_text("family: heavy_pendulum\nnum_tasks: 2\nhorizon: 50\n")
    _ok(_cugro("collect", "--task-file", "tasks.yaml", "--profile", "test", "--out", "data", cwd=tmp_path,
               site=family_package))
    files = sorted((tmp_path / "data").glob("*.mcap"))
    datasets = [read_dataset(f) for f in files]               # reading imports nothing of the package
    assert "cugro_test_families" not in sys.modules
    assert [d.spec.params for d in datasets] == [{"g": 9.81, "mass": 1.0}, {"g": 4.0, "mass": 1.5}]
    for d in datasets:
        assert d.spec.definition["provided_by"] == PROVIDER
        assert d.spec.definition["env_factory"] == "cugro_test_families:make"
        _assert_package_reward(d)

    _ok(_cugro("train", *map(str, files), "--config", "test", "--out", "run", "--quiet", cwd=tmp_path,
               site=family_package))
    manifest = json.loads((tmp_path / "run" / "task_01" / "manifest.json").read_text())
    assert [t["spec"]["definition"]["provided_by"] for t in manifest["tasks"]] == [PROVIDER] * 2
    _ok(_cugro("evaluate", "run", "--episodes", "2", "--json", "scores.json", cwd=tmp_path, site=family_package))
    rows = json.loads((tmp_path / "scores.json").read_text())
    assert rows["tasks"] == [0, 1] and all(math.isfinite(r) for task in rows["episode_returns"] for r in task)

    missing = _cugro("evaluate", "run", "--episodes", "2", cwd=tmp_path)       # the package is not installed
    assert missing.returncode != 0
    assert "Traceback" not in missing.stderr
    assert "no module named 'cugro_test_families'" in missing.stderr and f"{PROVIDER}: install it" in missing.stderr


def test_collect_refuses_options_a_task_file_overrides(tmp_path):
    (tmp_path / "tasks.yaml").write_text("family: {name: p, env_id: Pendulum-v1}\ntasks:\n  - params: {g: 3.0}\n")
    for extra, match in ((["--horizon", "50"], "--horizon applies to --family"),
                         (["--sample-seed", "1"], "--sample-seed applies to --family"),
                         (["--tasks", "2"], "--tasks must be an integer in [1, 1]")):
        result = _cugro("collect", "--task-file", "tasks.yaml", "--out", "d", *extra, cwd=tmp_path)
        assert result.returncode == 2 and match in result.stderr, result.stderr
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


def _pipeline_profile(tmp_path: pathlib.Path, **simulator: object) -> pathlib.Path:
    data = yaml.safe_load((ROOT / "config" / "pipeline_test.yaml").read_text())
    for section in (data["simulator"], data["eval"]["simulator"]):
        section["ros__parameters"].update(simulator)
    path = tmp_path / "pipeline_mine.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _run_pipeline(tmp_path: pathlib.Path, *args: str, site: pathlib.Path | None = None):
    result = _cugro("pipeline", *args, "--out", "run", cwd=tmp_path, site=site, timeout=400)
    _ok(result)
    out = tmp_path / "run"
    datasets = [read_dataset(f) for f in sorted((out / "datasets").glob("*.mcap"))]
    doc = json.loads((out / "results.json").read_text())
    assert doc["pipeline"]["complete"] and doc["pipeline"]["transport"].startswith("ros2")
    matrix = doc["methods"]["cugro"]["returns"]
    assert len(matrix) == 2 and all(math.isfinite(v) for row in matrix for v in row if v is not None)
    assert sorted(p.name for p in (out / "checkpoints").iterdir() if p.name.startswith("task_")) == \
        ["task_00", "task_01"]
    return datasets, result


@pytest.mark.skipif(not INSTALLED, reason="run scripts/setup.sh (colcon build) first")
def test_a_packages_family_named_by_the_simulators_family_parameter_runs_through_the_pipeline(
        family_package, tmp_path):
    profile = _pipeline_profile(tmp_path, family="heavy_pendulum")
    datasets, _ = _run_pipeline(tmp_path, "--config", profile.name, site=family_package)
    assert [d.spec.params for d in datasets] == [{"g": 9.81, "mass": 1.0}, {"g": 4.0, "mass": 1.5}]
    for d in datasets:
        _assert_package_reward(d)
