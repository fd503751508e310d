"""Nodes started the way `ros2 run` / `ros2 launch` start them: installed executables in processes of their own.

`NodeProcess` sources the colcon install and execs `install/cugro_ros/lib/cugro_ros/<exe>` with ROS
arguments, in a working directory of the test's choosing (launch starts every node in its own), and
stops it as launch does on Ctrl-C: the terminal's SIGINT to the whole group, then launch's own SIGINT.
"""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL_LIB = ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros"


def subprocess_env() -> dict[str, str]:
    """This session's ROS_DOMAIN_ID / discovery range (conftest), the install prefix on the ament index."""
    env = dict(os.environ)
    venv = pathlib.Path(sys.executable).resolve().parents[1]
    env["AMENT_PREFIX_PATH"] = f"{ROOT / 'install' / 'cugro_ros'}:{venv}"
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


class NodeProcess:
    def __init__(self, executable: str, *ros_args: str, cwd: pathlib.Path, log: pathlib.Path):
        assert (INSTALL_LIB / executable).exists(), f"{INSTALL_LIB / executable} missing: run scripts/setup.sh"
        self.name = executable
        self.log = log
        command = " ".join([f". {ROOT / 'install' / 'local_setup.bash'} && exec {INSTALL_LIB / executable}",
                            "--ros-args", *ros_args])
        self._out = open(log, "w")
        # A process group of its own, as a terminal gives a command: Ctrl-C reaches the node and its children.
        self.proc = subprocess.Popen(["bash", "-c", command], cwd=cwd, env=subprocess_env(), stdout=self._out,
                                     stderr=subprocess.STDOUT, text=True, start_new_session=True)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def output(self) -> str:
        if not self._out.closed:
            self._out.flush()
        return self.log.read_text(errors="replace")

    def interrupt_like_launch(self, gap_s: float = 0.05) -> None:
        """Ctrl-C under `ros2 launch`: the terminal's SIGINT to the process group (the node and, for the
        learner, its worker), then launch's own SIGINT to the node."""
        if self.alive():
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            time.sleep(gap_s)
        if self.alive():
            self.proc.send_signal(signal.SIGINT)

    def kill(self) -> None:
        """`kill -9` of the node (its children notice: the learner's worker dies with its parent)."""
        if self.alive():
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def wait(self, timeout: float = 20.0) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            raise AssertionError(f"{self.name} did not exit within {timeout} s:\n{self.output()[-3000:]}") from None
        finally:
            self._out.close()

    def stop_and_check_clean(self, timeout: float = 20.0) -> None:
        """Interrupt as launch does; the node must exit 0 with no traceback."""
        self.interrupt_like_launch()
        code = self.wait(timeout)
        out = self.output()
        assert code == 0, f"{self.name} exited with {code}:\n{out[-3000:]}"
        assert "Traceback" not in out, f"{self.name} printed a traceback:\n{out[-3000:]}"
