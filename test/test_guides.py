"""The guides, followed literally: every file a guide gives (a fenced yaml block whose first line is
`# NAME`) is written as given, and every line of its fenced bash blocks runs in order, as written, in one
fresh working directory, in the environment `. scripts/setup.sh` leaves (the venv, the install's
local_setup.bash, its executables on PATH). A line ending in `&` runs in the background, as in a shell,
and must still be running at the end, when it gets a Ctrl-C and must exit 0. The only change to a line is
the page's path mapping (`examples/` -> the repository's). docs/*.md pages run here are not run again by
test_doc_commands.py."""

from __future__ import annotations

import json
import math
import os
import pathlib
import re
import signal
import subprocess
import sys

import pytest
import yaml
from helpers import subprocess_env

from cugro_ros.core.data import read_dataset

ROOT = pathlib.Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)
INSTALLED = (ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros" / "learner").exists()
GUIDES = ("docs/your-environment.md", "docs/your-robot.md")
pytestmark = pytest.mark.skipif(not INSTALLED, reason="run scripts/setup.sh (colcon build) first")


def guide_steps(page: str, paths: dict[str, str] | None = None) -> tuple[dict[str, str], list[str]]:
    """({file name: text} of the page's `# NAME` yaml blocks, [every bash line in page order, paths mapped])."""
    files, commands = {}, []
    for lang, body in BLOCK.findall((ROOT / page).read_text()):
        first, _, rest = body.partition("\n")
        if lang == "yaml" and re.fullmatch(r"# [\w.\-]+\.yaml", first):
            files[first[2:]] = rest
        elif lang == "bash":
            commands += [line for line in body.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    for old, new in (paths or {}).items():
        commands = [c.replace(old, new) for c in commands]
    return files, commands


def _guide_env() -> dict[str, str]:
    """The environment after `. scripts/setup.sh`: the venv first on PATH, install/local_setup.bash sourced,
    the install's executables on PATH (a line then runs as `bash -c LINE`, which execs a simple command)."""
    base = subprocess_env(PATH=f"{pathlib.Path(sys.executable).parent}:{os.environ['PATH']}")
    dump = subprocess.run(["bash", "-c", f". {ROOT / 'install' / 'local_setup.bash'} && env -0"], env=base,
                          capture_output=True, check=True).stdout
    env = dict(item.split("=", 1) for item in dump.decode().split("\0") if "=" in item)
    env["PATH"] = f"{ROOT / 'install' / 'cugro_ros' / 'lib' / 'cugro_ros'}:{env['PATH']}"
    return env


class Guide:
    def __init__(self, page: str, cwd: pathlib.Path, paths: dict[str, str] | None = None):
        self.page, self.cwd = page, cwd
        self.files, self.commands = guide_steps(page, paths)
        self.env = _guide_env()
        self.background: list[tuple[str, subprocess.Popen, pathlib.Path]] = []
        self.results: list[subprocess.CompletedProcess] = []     # the foreground lines', in order

    def run(self) -> None:
        assert self.commands, f"{self.page} has no commands"
        for name, text in self.files.items():
            (self.cwd / name).write_text(text)
        for i, command in enumerate(self.commands):
            if command.endswith("&"):
                log = self.cwd / f"background_{i}.log"
                proc = subprocess.Popen(["bash", "-c", command[:-1].strip()], cwd=self.cwd, env=self.env,
                                        stdout=log.open("w"), stderr=subprocess.STDOUT, start_new_session=True)
                self.background.append((command, proc, log))
                continue
            result = subprocess.run(["bash", "-c", command], cwd=self.cwd, env=self.env, capture_output=True,
                                    text=True, timeout=400)
            assert result.returncode == 0, (f"{self.page}: `{command}` exited {result.returncode}\n"
                                            f"{result.stdout[-2000:]}\n{result.stderr[-3000:]}\n{self.logs()}")
            self.results.append(result)

    def logs(self) -> str:
        return "\n".join(f"--- {c}\n{log.read_text()[-1500:]}" for c, _, log in self.background)

    def stop(self) -> dict[str, tuple[int | None, str]]:
        """Ctrl-C to every background line still running; {command: (exit code, output)}."""
        out = {}
        for command, proc, log in self.background:
            try:
                proc.wait(timeout=2)      # one a guide line stopped itself (pkill) may still be on its way out
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGINT)
                try:
                    proc.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
            out[command] = (proc.returncode, log.read_text())
        return out


def test_your_environment_guide(tmp_path):
    guide = Guide("docs/your-environment.md", tmp_path)
    assert list(guide.files) == ["my_pendulum.yaml"] and len(guide.commands) == 5
    guide.run()
    results = guide.results
    specs = [json.loads(line) for line in results[0].stdout.splitlines()]
    assert [s["params"] for s in specs] == [{"g": 9.81}, {"g": 5.0}]
    datasets = [read_dataset(f) for f in sorted((tmp_path / "data").glob("*.mcap"))]
    assert [d.spec.params["g"] for d in datasets] == [9.81, 5.0]
    assert (tmp_path / "run" / "task_01" / "manifest.json").is_file()
    assert json.loads((tmp_path / "run" / "results.json").read_text())["methods"]["cugro"]
    assert "my_pendulum" in results[3].stdout                     # cugro evaluate's table names the tasks
    doc = json.loads((tmp_path / "pipeline_run" / "results.json").read_text())
    assert doc["pipeline"]["complete"] and len(doc["methods"]["cugro"]["returns"]) == 2
    # the pipeline's datasets: the family's definition recorded, the file's horizon (the profile's is 40)
    recorded = [read_dataset(f) for f in sorted((tmp_path / "pipeline_run" / "datasets").glob("*.mcap"))]
    assert [d.spec.definition for d in recorded] == [{"name": "my_pendulum", "env_id": "Pendulum-v1"}] * 2
    assert [(d.spec.params["g"], d.spec.horizon) for d in recorded] == [(9.81, 100), (5.0, 100)]
    params = yaml.safe_load((tmp_path / "pipeline_run" / "params.yaml").read_text())
    assert params["simulator"]["ros__parameters"]["task_file"] == str(tmp_path / "my_pendulum.yaml")
    assert "family" not in params["simulator"]["ros__parameters"]


def _robot_counts(output: str) -> dict[str, int]:
    line = next(x for x in output.splitlines() if x.startswith("stand_in_robot: {"))
    return json.loads(line.split(": ", 1)[1].replace("'", '"'))


def test_your_robot_guide(tmp_path):
    guide = Guide("docs/your-robot.md", tmp_path, {"examples/": f"{ROOT}/examples/"})
    assert list(guide.files) == ["robot.yaml", "my_robot.yaml"]
    try:
        guide.run()
    finally:
        stopped = guide.stop()
    files = sorted((tmp_path / "datasets").glob("*.mcap"))
    assert len(files) == 1
    data = read_dataset(files[0])
    assert len(data) == 300 and data.obs.shape == (300, 2) and data.actions.shape == (300, 1)
    assert data.spec.family == "stand_in_pendulum" and math.isfinite(data.behavior_return)
    assert data.truncated.sum() >= 3 and not data.terminated.any()   # the robot's episode ends are time limits
    assert (tmp_path / "run" / "task_00" / "manifest.json").is_file()
    command = next(r.stdout for r in guide.results if "topic echo" in r.args[-1])   # a command the policy sent
    assert re.search(r"data:\s*\n- (-?\d+\.\d+)", command), command
    # every background line was still running and stopped cleanly on Ctrl-C; the robot moved under the policy
    assert all(code == 0 for code, _ in stopped.values()), guide.logs()
    robot_log = next(out for c, (_, out) in stopped.items() if "stand_in_robot" in c)
    policy_log = next(out for c, (_, out) in stopped.items() if "policy" in c)
    assert "Traceback" not in robot_log + policy_log, guide.logs()
    assert _robot_counts(robot_log)["steps"] > 300 and "serving" in policy_log
