"""The docs' `ros2` command examples, run as written: every `ros2 ...` line of a code block (fenced or
indented) of README.md and docs/*.md, and the inline `ros2 topic pub` / `ros2 service call` /
`ros2 param set` examples of docs/interfaces.md and docs/scale-out.md, is run by the scenario of its page.

A long-running line (`ros2 run`, `ros2 launch`) runs until `ros2 node list` shows its nodes, then takes a
Ctrl-C and must exit 0 without a traceback; a short one (`ros2 service call`, `ros2 param set`,
`ros2 topic pub --once`) runs to completion and must exit 0 with the output that shows it worked (the
answer, the node's reaction, or the output the doc itself quotes after `# ->`). The only change to a line
is the page's documented path mapping (`PATHS`); each line runs in a working directory prepared for it.
Each page's last assertion is that every line extracted from it was run, so a new example on a page
fails here until its scenario runs it, and a page with examples but no scenario fails too.
"""

from __future__ import annotations

import json
import pathlib
import re
import time

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from helpers import ROOT, spin_until, tiny_run_dir
from rclpy.executors import SingleThreadedExecutor
from ros_tools import Command, requires_ros2, shell, wait_for_nodes

from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.data import write_dataset
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.runs.topology import NODES

SKIPPED_DIRS = ("experiments", "results")       # generated reports, not instructions
GUIDES = ("docs/your-environment.md", "docs/your-robot.md")   # followed literally by test_guides.py
INLINE_PAGES = ("docs/interfaces.md", "docs/scale-out.md")
INLINE = re.compile(r"`(ros2 (?:topic pub|service call|param set) [^`]*)`")
# The node names `ros2 launch cugro_ros continual.launch.py` starts (as test/test_launch_file.py names them).
LAUNCHED = [f"{'/' + n.namespace if n.namespace else ''}/{n.name}" for n in NODES]


# ---------------------------------------------------------------------------------------------------
# Extraction


def _strip_comment(line: str) -> tuple[str, str]:
    """(command, comment): a `#` starts a comment only outside quotes and at a word's start, as in bash."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == "\\" and quote == '"':
                continue
            if ch == quote and not (quote == '"' and line[i - 1] == "\\"):
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip(), line[i + 1:].strip()
    return line.rstrip(), ""


def _command(text: str) -> str | None:
    text = text.strip()
    if text.startswith("$ "):
        text = text[2:].lstrip()
    return text if text.startswith("ros2 ") else None


def extract(page: str) -> dict[str, str]:
    """{command: its trailing comment} of every `ros2` example on `page` (a path relative to ROOT)."""
    found: dict[str, str] = {}

    def add(text: str) -> None:
        command, comment = _strip_comment(text)
        found[command] = comment

    lines = (ROOT / page).read_text().splitlines()
    fenced, previous_blank_or_code = False, True
    for line in lines:
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        indented = not fenced and (line.startswith("    ") or line.startswith("\t")) and previous_blank_or_code
        if (fenced or indented) and (text := _command(line)):
            add(text)
        previous_blank_or_code = not line.strip() or indented
    if page in INLINE_PAGES:
        for match in INLINE.finditer("\n".join(lines)):
            add(match.group(1))
    return found


def pages() -> list[str]:
    docs = [p for p in sorted((ROOT / "docs").rglob("*.md"))
            if not any(part in SKIPPED_DIRS for part in p.relative_to(ROOT / "docs").parts[:-1])]
    return ["README.md", *(str(p.relative_to(ROOT)) for p in docs if str(p.relative_to(ROOT)) not in GUIDES)]


class Page:
    """One page's extracted lines, its path mapping, and the set of lines a scenario has run."""

    def __init__(self, page: str, paths: dict[str, str], tmp_path: pathlib.Path):
        self.page = page
        self.commands = extract(page)
        self.paths = paths
        self.tmp_path = tmp_path
        self.ran: set[str] = set()
        self.started: list[Command] = []
        assert self.commands, f"{page} has no ros2 examples any more: drop its scenario"

    def line(self, part: str) -> str:
        """The extracted line `part`, or the one line that contains it (the scenario names the line it runs)."""
        hits = [part] if part in self.commands else [c for c in self.commands if part in c]
        assert len(hits) == 1, f"{self.page}: {len(hits)} examples contain {part!r}: {sorted(self.commands)}"
        return hits[0]

    def _as_run(self, line: str) -> str:
        for placeholder, path in self.paths.items():
            line = line.replace(placeholder, path)
        return line

    def start(self, part: str, cwd: pathlib.Path) -> Command:
        line = self.line(part)
        self.ran.add(line)
        cwd.mkdir(parents=True, exist_ok=True)
        command = Command(self._as_run(line), cwd=cwd, log=self.tmp_path / f"cmd{len(self.started)}.log")
        self.started.append(command)
        return command

    def run(self, part: str, cwd: pathlib.Path, expect: str | None = None, timeout: float = 30.0) -> str:
        """A short line to completion: exit 0, and `expect` (or the doc's `# -> "..."`) in its output."""
        line = self.line(part)
        self.ran.add(line)
        done = shell(self._as_run(line), cwd=cwd, timeout=timeout)
        out = done.stdout + done.stderr
        assert done.returncode == 0 and "Traceback" not in out, f"`{line}` exited {done.returncode}:\n{out}"
        quoted = re.search(r'->\s*"([^"]*?)(?:\.\.\.)?"', self.commands[line])
        for wanted in filter(None, (expect, quoted and quoted.group(1))):
            assert wanted in out, f"`{line}`: {wanted!r} not in its output:\n{out}"
        return out

    def check_all_ran(self) -> None:
        for placeholder in self.paths:
            assert any(placeholder in c for c in self.ran), f"{self.page}: mapping of {placeholder!r} unused"
        missing = sorted(set(self.commands) - self.ran)
        assert not missing, f"{self.page}: examples no scenario runs: {missing}"

    def kill_all(self) -> None:
        for command in self.started:
            command.kill()


def stop_cleanly(*commands: Command, within: float = 15.0) -> None:
    """Ctrl-C to each (at once, as to the terminals they run in): exit 0, no traceback, within `within` s."""
    start = time.monotonic()
    for command in commands:
        command.interrupt()
    for command in commands:
        code, _, out = command.stop(timeout=within + 5)
        seconds = time.monotonic() - start
        assert code == 0 and "Traceback" not in out, f"`{command.command}` exited {code} on Ctrl-C:\n{out[-4000:]}"
        assert "escalating to 'SIGTERM'" not in out, f"`{command.command}`: a node ignored Ctrl-C:\n{out[-4000:]}"
        assert seconds < within, f"`{command.command}` took {seconds:.1f} s to stop on Ctrl-C"


def wait_output(command: Command, text: str, timeout: float = 30.0) -> str:
    deadline = time.monotonic() + timeout
    while text not in (out := command.output()):
        assert command.alive(), f"`{command.command}` exited ({command.proc.returncode}):\n{out[-4000:]}"
        assert time.monotonic() < deadline, f"`{command.command}` did not print {text!r} in {timeout} s:\n" \
                                            f"{out[-4000:]}"
        time.sleep(0.2)
    return out


def up(*commands: Command, nodes: tuple[str, ...], timeout: float = 60.0) -> None:
    """Until `ros2 node list` shows `nodes`, failing at once with its output if a command exited. Each of
    our nodes logs a line once it is set up: that is waited for in the logs first, since polling
    `ros2 node list` (a Python process every 0.3 s) would take one of this machine's two cores from the
    nodes starting up."""
    loggers = [f"[{name.strip('/').replace('/', '.')}]: " for name in nodes]
    deadline = time.monotonic() + timeout
    while not all(tag in "".join(c.output() for c in commands) for tag in loggers):
        for command in commands:
            assert command.alive(), f"`{command.command}` exited ({command.proc.returncode}):\n" \
                                    f"{command.output()[-4000:]}"
        assert time.monotonic() < deadline, f"not every one of {nodes} logged in {timeout} s"
        time.sleep(0.2)
    try:
        wait_for_nodes(*nodes, timeout=timeout)
    finally:
        for command in commands:
            assert command.alive(), f"`{command.command}` exited ({command.proc.returncode}):\n" \
                                    f"{command.output()[-4000:]}"


@pytest.fixture
def page(tmp_path):
    made: list[Page] = []

    def make(name: str, paths: dict[str, str] | None = None) -> Page:
        made.append(Page(name, paths or {}, tmp_path))
        return made[-1]

    yield make
    for p in made:
        p.kill_all()


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> pathlib.Path:
    """A working directory holding `runs/ckpt`: a real 3-task HalfCheetah-Vel run (task_00..task_02) at
    the `test` profile, a few steps each."""
    work = tmp_path_factory.mktemp("doc_work")
    tiny_run_dir(work / "runs" / "ckpt", num_tasks=3)
    return work


# ---------------------------------------------------------------------------------------------------
# Scenarios, one per page


def test_every_page_with_ros2_examples_has_a_scenario():
    with_examples = {p for p in pages() if extract(p)}
    assert with_examples == set(SCENARIOS), f"pages with ros2 examples and no scenario: " \
                                            f"{sorted(with_examples - set(SCENARIOS))}; stale: " \
                                            f"{sorted(set(SCENARIOS) - with_examples)}"


def test_extraction_strips_comments_but_not_quoted_hashes():
    assert _strip_comment('ros2 topic pub t std_msgs/msg/String "{data: \'#1\'}"   # note') == \
        ('ros2 topic pub t std_msgs/msg/String "{data: \'#1\'}"', "note")
    assert _strip_comment("ros2 param set /simulator task_index 9     # -> \"x\"") == \
        ("ros2 param set /simulator task_index 9", '-> "x"')


@requires_ros2
def test_getting_started_md(page, work, tmp_path):
    # The apt path's colcon workspace is this checkout: src/cugro_ros/ is the repository root.
    doc = page("docs/getting-started.md", {"src/cugro_ros/": f"{ROOT}/",
                                           "/path/to/checkpoint": str(work / "runs" / "ckpt")})
    sim = doc.start("ros2 run cugro_ros simulator", tmp_path / "ws")
    policy = doc.start("ros2 run cugro_ros policy", tmp_path / "ws")
    up(sim, policy, nodes=("/simulator", "/policy"))
    wait_output(policy, "serving ")
    wait_output(sim, "task 1/5")
    stop_cleanly(sim, policy)

    launch = doc.start("ros2 launch cugro_ros continual.launch.py", tmp_path / "launch")
    up(launch, nodes=tuple(LAUNCHED))
    stop_cleanly(launch, within=5.0)
    doc.check_all_ran()


@requires_ros2
def test_simulator_md(page, tmp_path):
    doc = page("docs/simulator.md")
    # Both start-up variants at once (the workspace of `install/cugro_ros/share/...` is this checkout): both
    # are named /simulator, so each one's own first log line tells that it is up.
    shipped = doc.start("ros2 run cugro_ros simulator --ros-args --params-file install/", ROOT)
    hopper = doc.start("ros2 run cugro_ros simulator --ros-args -p task_file:=tasks_hopper_vel.yaml", tmp_path)
    up(shipped, hopper, nodes=("/simulator",))
    wait_output(shipped, "task 1/5 halfcheetah_vel[0]")
    out = wait_output(hopper, "mode realtime at 125 Hz")
    assert "hopper_vel[0]" in out, out
    stop_cleanly(shipped, hopper)

    # The switches, in the page's order, on the plain lockstep simulator (5 HalfCheetah-Vel tasks).
    sim = doc.start("ros2 run cugro_ros simulator", tmp_path)   # the one line that is just that
    up(sim, nodes=("/simulator",))
    doc.run("ros2 service call /simulator/next_task", tmp_path, "success=True, message=\"switched to task 1")
    doc.run("ros2 service call /simulator/reset", tmp_path, "success=True, message=\"restarted task 1")
    doc.run("ros2 service call /simulator/pause", tmp_path, "success=True, message='paused'")
    doc.run("ros2 param set /simulator task_index 3", tmp_path, "Set parameter successful")
    doc.run("ros2 param set /simulator task_file", tmp_path, "Set parameter successful")
    doc.run("ros2 param set /simulator seed", tmp_path, "Set parameter successful")
    doc.run("ros2 param set /simulator mode", tmp_path, "Set parameter successful")
    doc.run("ros2 param set /simulator task_index 9", tmp_path, "Setting parameter failed")
    out = wait_output(sim, "mode realtime")
    assert "task 4/5 walker_params[3]" in out and "seed 11" in out, out
    stop_cleanly(sim)
    doc.check_all_ran()


@requires_ros2
def test_collection_md(page, tmp_path):
    doc = page("docs/collection.md")
    sim = doc.start("ros2 run cugro_ros simulator", tmp_path)
    collector = doc.start("ros2 run cugro_ros collector", tmp_path)
    up(sim, collector, nodes=("/simulator", "/collector"))
    stop_cleanly(sim, collector)
    doc.check_all_ran()


@requires_ros2
def test_datasets_md(page, tmp_path):
    doc = page("docs/datasets.md")
    recorder = doc.start("ros2 run cugro_ros recorder", tmp_path)
    up(recorder, nodes=("/recorder",))
    stop_cleanly(recorder)
    doc.check_all_ran()


@requires_ros2
def test_pipeline_md(page, work, tmp_path):
    doc = page("docs/pipeline.md")
    ckpt = work / "runs" / "ckpt"
    # Two rounds of nodes whose names do not clash, each launch in a working directory of its own (where
    # the profile's relative paths land). The learner starts in a fresh one (it makes runs/ckpt); the
    # policies read the prepared runs/ckpt.
    robot1 = doc.start("ros2 launch cugro_ros continual.launch.py namespace:=robot1", tmp_path / "robot1")
    learner = doc.start("ros2 run cugro_ros learner", tmp_path / "learn")
    newest = doc.start("ros2 run cugro_ros policy --ros-args -p checkpoint:=runs/ckpt", work)
    up(robot1, learner, newest, nodes=(*(f"/robot1{n}" for n in LAUNCHED), "/learner", "/policy"))
    wait_output(newest, f"serving {ckpt / 'task_02'} (3 task(s)")
    wait_output(learner, "datasets accepted inside")
    stop_cleanly(robot1, learner, newest, within=5.0)

    quick = doc.start("ros2 launch cugro_ros continual.launch.py profile:=quick", tmp_path / "quick")
    pinned = doc.start("ros2 run cugro_ros policy --ros-args -p checkpoint:=runs/ckpt/task_02", work)
    up(quick, pinned, nodes=(*LAUNCHED, "/policy"))
    wait_output(pinned, f"serving {ckpt / 'task_02'} (3 task(s)")
    stop_cleanly(quick, pinned, within=5.0)
    doc.check_all_ran()


def _policy(checkpoint: pathlib.Path, cwd: pathlib.Path, log: pathlib.Path) -> Command:
    """The page's subscriber, started by hand (not an example of the page)."""
    return Command(f"ros2 run cugro_ros policy --ros-args -p checkpoint:={checkpoint} -p diagnostics_period_s:=0.2",
                   cwd=cwd, log=log)


@requires_ros2
def test_interfaces_md(page, work, tmp_path, rclpy_context):
    doc = page("docs/interfaces.md")
    policy = _policy(work / "runs" / "ckpt", tmp_path, tmp_path / "policy.log")
    try:
        up(policy, nodes=("/policy",))
        wait_output(policy, "serving ")
        # The policy's reports show which head the task spec published from the shell selected.
        node = rclpy.create_node("doc_watcher", context=rclpy_context)
        reports: list[dict] = []
        node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: reports.extend(
            {"message": s.message, **{kv.key: kv.value for kv in s.values}} for s in m.status), 10)
        executor = SingleThreadedExecutor(context=rclpy_context)
        executor.add_node(node)
        line = doc.line("ros2 topic pub --once")
        quoted = re.search(r"data: '(.*)'}\"", line)
        assert quoted, f"no TaskSpec JSON in `{line}`"
        spec = json.loads(quoted.group(1).replace('\\"', '"'))
        doc.run("ros2 topic pub --once", tmp_path, "publishing #1")
        try:
            spin_until(executor, lambda: any(r["message"] == f"serving head {spec['index']}" for r in reports),
                       f"the policy serving head {spec['index']} for the published task", timeout=20,
                       describe=lambda: str(reports[-1:]))
        finally:
            executor.shutdown()
            node.destroy_node()
        stop_cleanly(policy)
    finally:
        policy.kill()
    doc.check_all_ran()


@requires_ros2
def test_scale_out_md(page, work, tmp_path):
    ckpt = work / "runs" / "ckpt"
    data = tmp_path / "data"
    doc = page("docs/scale-out.md", {"/data/checkpoints/task_0K": str(ckpt / "task_01"),
                                     "/data/datasets/": f"{data / 'datasets'}/"})
    spec = reference_tasks("halfcheetah_vel", 4, horizon=20)[3]
    (data / "datasets").mkdir(parents=True)
    write_dataset(data / "datasets" / "task003_halfcheetah_vel.mcap", scripted_dataset(spec, 60, seed=3))
    # The subscribers, started by hand: the policy serving task_00 of the run, a learner reading the datasets.
    policy = _policy(ckpt / "task_00", tmp_path, tmp_path / "policy.log")
    learner = Command(f"ros2 run cugro_ros learner --ros-args -p config:=test -p checkpoint_dir:={tmp_path / 'ckpt'} "
                      f"-p \"dataset_roots:=['{data / 'datasets'}']\"", cwd=tmp_path, log=tmp_path / "learner.log")
    try:
        up(policy, learner, nodes=("/policy", "/learner"))
        wait_output(policy, f"serving {ckpt / 'task_00'} ")
        doc.run("/checkpoint std_msgs/msg/String", tmp_path, "publishing #1")
        wait_output(policy, f"serving {ckpt / 'task_01'} (2 task(s), from announcement")
        doc.run("/learner/learn std_msgs/msg/String", tmp_path, "publishing #1")
        wait_output(learner, "queued halfcheetah_vel[3]")
        stop_cleanly(policy, learner)
    finally:
        policy.kill()
        learner.kill()
    doc.check_all_ran()


SCENARIOS = {"docs/getting-started.md": test_getting_started_md, "docs/simulator.md": test_simulator_md,
             "docs/collection.md": test_collection_md, "docs/datasets.md": test_datasets_md,
             "docs/pipeline.md": test_pipeline_md, "docs/interfaces.md": test_interfaces_md,
             "docs/scale-out.md": test_scale_out_md}
