"""The guides, followed literally: every file a guide gives (a fenced yaml block whose first line is
`# NAME`) is written as given, and every line of its fenced bash blocks runs in order, as written, in one
fresh working directory, with the suite's commands on PATH as after `. scripts/setup.sh`."""

from __future__ import annotations

import json
import os
import pathlib
import re
import shlex
import subprocess
import sys

import pytest
from helpers import subprocess_env

from cugro_ros.core.data import read_dataset

ROOT = pathlib.Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.S | re.M)
INSTALLED = (ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros" / "learner").exists()


def guide_steps(page: str) -> tuple[dict[str, str], list[str]]:
    """({file name: text} of the page's `# NAME` yaml blocks, [every bash line in page order])."""
    files, commands = {}, []
    for lang, body in BLOCK.findall((ROOT / page).read_text()):
        first, _, rest = body.partition("\n")
        if lang == "yaml" and re.fullmatch(r"# [\w.\-]+\.yaml", first):
            files[first[2:]] = rest
        elif lang == "bash":
            commands += [line for line in body.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    return files, commands


def follow(page: str, cwd: pathlib.Path) -> list[subprocess.CompletedProcess]:
    files, commands = guide_steps(page)
    assert commands, f"{page} has no commands"
    for name, text in files.items():
        (cwd / name).write_text(text)
    # the shell `. scripts/setup.sh` leaves: the venv, the install's local_setup.bash, its executables on PATH
    env = subprocess_env(PATH=f"{pathlib.Path(sys.executable).parent}:{os.environ['PATH']}")
    prelude = (f". {shlex.quote(str(ROOT / 'install' / 'local_setup.bash'))} && "
               f"export PATH={shlex.quote(str(ROOT / 'install' / 'cugro_ros' / 'lib' / 'cugro_ros'))}:$PATH && ")
    results = []
    for command in commands:
        result = subprocess.run(["bash", "-c", prelude + command], cwd=cwd, env=env, capture_output=True,
                                text=True, timeout=400)
        assert result.returncode == 0, f"{page}: `{command}` exited {result.returncode}\n{result.stdout[-2000:]}\n" \
                                       f"{result.stderr[-3000:]}"
        results.append(result)
    return results


@pytest.mark.skipif(not INSTALLED, reason="run scripts/setup.sh (colcon build) first")
def test_your_environment_guide(tmp_path):
    files, commands = guide_steps("docs/your-environment.md")
    assert list(files) == ["my_pendulum.yaml"] and len(commands) == 5
    results = follow("docs/your-environment.md", tmp_path)
    specs = [json.loads(line) for line in results[0].stdout.splitlines()]
    assert [s["params"] for s in specs] == [{"g": 9.81}, {"g": 5.0}]
    datasets = [read_dataset(f) for f in sorted((tmp_path / "data").glob("*.mcap"))]
    assert [d.spec.params["g"] for d in datasets] == [9.81, 5.0]
    assert (tmp_path / "run" / "task_01" / "manifest.json").is_file()
    assert json.loads((tmp_path / "run" / "results.json").read_text())["methods"]["cugro"]
    assert "my_pendulum" in results[3].stdout                     # cugro evaluate's table names the tasks
    doc = json.loads((tmp_path / "pipeline_run" / "results.json").read_text())
    assert doc["pipeline"]["complete"] and len(doc["methods"]["cugro"]["returns"]) == 2
