"""The standard ROS 2 command-line tools (`ros2 run`, `ros2 launch`, `ros2 topic`, `ros2 param`,
`ros2 service`), run as a user runs them: the `ros2` executable in a subprocess of its own, with this
session's ROS domain, the install prefix on the ament index, in a working directory of the test's choosing.

Where neither an apt ROS 2 nor the tool kit (`../shared/ros-tools/`, installed by scripts/test.sh) is
present, the tests that need them skip with `TOOLS_MISSING` as the reason.
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import pytest
from helpers import subprocess_env

ROS2 = shutil.which("ros2")
_NEEDED = ("ros2cli", "ros2pkg", "ros2run", "ros2node", "ros2topic", "ros2param", "ros2service", "ros2launch",
           "launch_ros")   # package.xml's <test_depend>s (test/test_package_xml.py TEST_TOOLS)
_missing = [name for name in _NEEDED if importlib.util.find_spec(name) is None]
TOOLS_MISSING = (None if ROS2 and not _missing else
                 "the ROS 2 command-line tools are not installed (no apt ROS 2 and no ../shared/ros-tools kit; "
                 f"missing: {', '.join(_missing) or 'the ros2 executable'}). scripts/test.sh installs the kit "
                 "when it is there; by hand: bash ../shared/ros-tools/install.sh inside the venv")
requires_ros2 = pytest.mark.skipif(TOOLS_MISSING is not None, reason=TOOLS_MISSING or "")


def ros2(*args: str, timeout: float = 30.0, cwd: pathlib.Path | None = None, check: bool = True,
         env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """`ros2 ARGS...` to completion; AssertionError with its output on a non-zero exit (`check`) or a hang."""
    try:
        done = subprocess.run([ROS2, *args], cwd=cwd, env=env or subprocess_env(), capture_output=True,
                              text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"`ros2 {' '.join(args)}` did not finish within {timeout} s:\n"
                             f"{exc.stdout or ''}{exc.stderr or ''}") from None
    if check and done.returncode != 0:
        raise AssertionError(f"`ros2 {' '.join(args)}` exited {done.returncode}:\n{done.stdout}{done.stderr}")
    return done


def wait_for_nodes(*names: str, timeout: float = 20.0) -> None:
    """Until `ros2 node list` shows every one of `names`, as a user checks before `ros2 param` / `ros2 service`:
    the first `ros2` command starts the daemon, which discovers the graph over the next second or so, and
    `ros2 param get` of a node it has not discovered yet says "Node not found"."""
    deadline = time.monotonic() + timeout
    while True:
        listed = set(ros2("node", "list", "--all", check=False).stdout.split())
        missing = [n for n in names if n not in listed]
        if not missing:
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"`ros2 node list` does not show {missing} after {timeout} s: {sorted(listed)}")
        time.sleep(0.3)


def concurrently(*steps: Callable[[], object]) -> None:
    """Run independent command sequences side by side, as users at several terminals would: each `ros2`
    call mostly waits (discovery, a service answer), 1.5-4 s apiece here. The first failure is raised."""
    with ThreadPoolExecutor(len(steps)) as pool:
        for future in [pool.submit(step) for step in steps]:
            future.result()


def shell(command: str, timeout: float = 30.0, cwd: pathlib.Path | None = None) -> subprocess.CompletedProcess:
    """A command line as a user types it into bash (quotes and all), to completion."""
    try:
        return subprocess.run(["bash", "-c", command], cwd=cwd, env=subprocess_env(), capture_output=True,
                              text=True, timeout=timeout)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f"`{command}` did not finish within {timeout} s:\n"
                             f"{exc.stdout or ''}{exc.stderr or ''}") from None


class Command:
    """A long-running command line (`ros2 launch ...`, `ros2 run ...`, `ros2 topic echo ...`) typed into a
    terminal: a process group of its own, so that `interrupt()` is the terminal's Ctrl-C to all of it."""

    def __init__(self, command: str, cwd: pathlib.Path, log: pathlib.Path, prelude: str = ""):
        """`prelude`: bash run before the command in the same shell (e.g. sourcing a setup file); the command
        is exec'd, so the process is the command itself."""
        self.command = command
        self.log = log
        self._out = open(log, "w")
        self.proc = subprocess.Popen(["bash", "-c", f"{prelude}exec {command}"], cwd=cwd, env=subprocess_env(),
                                     stdout=self._out, stderr=subprocess.STDOUT, text=True, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        if not self._out.closed:
            self._out.flush()
        return self.log.read_text(errors="replace")

    def interrupt(self) -> None:
        """Ctrl-C: SIGINT to the whole process group."""
        if self.alive():
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass

    def wait(self, timeout: float = 20.0) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
            raise AssertionError(f"`{self.command}` did not exit within {timeout} s:\n{self.output()[-4000:]}") \
                from None
        finally:
            self._out.close()

    def stop(self, timeout: float = 15.0) -> tuple[int, float, str]:
        """Ctrl-C, then wait: (exit code, seconds from the interrupt to the exit, whole output)."""
        start = time.monotonic()
        self.interrupt()
        code = self.wait(timeout)
        return code, time.monotonic() - start, self.output()

    def kill(self) -> None:
        if self.alive():
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=10)
        self._out.close()
