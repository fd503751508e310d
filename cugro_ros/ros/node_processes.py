"""The suite's installed executables as child processes, as `ros2 run` starts them (no rclpy here).

`executable_dir()` finds install/cugro_ros/lib/cugro_ros through the ament index (or beside the source
tree); `child_env()` is the environment a shell has after sourcing the install; `NodeProcess` starts
one node in a process group of its own that dies with its parent, and stops it with SIGINT.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


_libc_prctl = None
try:
    _libc_prctl = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # pragma: no cover - non-Linux
    pass


def _child_setup() -> None:
    """In the child before exec: die with the coordinator (Linux PR_SET_PDEATHSIG), own process group."""
    if _libc_prctl is not None:
        _libc_prctl(1, int(signal.SIGTERM), 0, 0, 0)


def executable_dir() -> Path:
    """install/cugro_ros/lib/cugro_ros, where `ros2 run cugro_ros <exe>` finds the executables."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix

        try:
            found = Path(get_package_prefix("cugro_ros")) / "lib" / "cugro_ros"
            if (found / "learner").exists():
                return found
        except (PackageNotFoundError, ValueError, OSError):
            pass
    except ImportError:  # pragma: no cover
        pass
    return ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros"


def child_env() -> dict[str, str]:
    """The coordinator's environment (loopback DDS and its domain included) after sourcing the colcon
    install's local_setup.bash, as a shell does before `ros2 run`; the ament prefixes always set."""
    env = dict(os.environ)
    setup = executable_dir().parents[2] / "local_setup.bash"
    if setup.is_file():
        out = subprocess.run(["bash", "-c", f". '{setup}' && env -0"], env=env, capture_output=True, check=False)
        if out.returncode == 0:
            sourced = dict(item.split("=", 1) for item in out.stdout.decode().split("\0") if "=" in item)
            for key in ("PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH", "PATH", "LD_LIBRARY_PATH"):
                if key in sourced:
                    env[key] = sourced[key]
    venv = Path(sys.executable).parent.parent
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in (str(executable_dir().parents[1]), str(venv)):
        if prefix not in prefixes:
            prefixes.append(prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


@dataclass
class NodeProcess:
    name: str
    executable: str
    args: list[str]
    log: Path
    proc: subprocess.Popen | None = None
    stopping: bool = False

    def start(self, env: dict[str, str]) -> None:
        exe = executable_dir() / self.executable
        if not exe.exists():
            raise FileNotFoundError(f"{exe} is missing: run `bash scripts/setup.sh` (colcon build) first")
        self.log.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log, "w") as out:
            out.write(f"$ {exe} {' '.join(self.args)}\n")
            out.flush()
            self.proc = subprocess.Popen([str(exe), *self.args], stdout=out, stderr=subprocess.STDOUT, env=env,
                                         start_new_session=True, preexec_fn=_child_setup)

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def interrupt(self) -> None:
        if self.alive:
            self.stopping = True
            self.proc.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float) -> int | None:
        if self.proc is None:
            return None
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()

    def tail(self, lines: int = 15) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""
