"""What many tests share: spinning an executor until something holds, a harness of nodes on one
executor, the environment of a subprocess started as a user would start it."""

from __future__ import annotations

import os
import pathlib
import sys
import time
from collections.abc import Callable

ROOT = pathlib.Path(__file__).resolve().parents[1]
INSTALL_PREFIX = ROOT / "install" / "cugro_ros"


def spin_until(executor, condition: Callable[[], bool], what: str = "condition", timeout: float = 10.0,
               describe: Callable[[], str] | None = None) -> None:
    """Spin `executor` until `condition()`; AssertionError naming `what` (and `describe()`) after `timeout` s."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            extra = f"; {describe()}" if describe is not None else ""
            raise AssertionError(f"timed out after {timeout} s waiting for {what}{extra}")
        executor.spin_once(timeout_sec=0.01)


def spin_for(executor, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


class NodeHarness:
    """Nodes under test and their test-side peers on one SingleThreadedExecutor."""

    def __init__(self, context, *nodes):
        from rclpy.executors import SingleThreadedExecutor

        self.executor = SingleThreadedExecutor(context=context)
        self.nodes = list(nodes)
        for node in nodes:
            self.executor.add_node(node)

    def describe(self) -> str:
        """Appended to a timeout's message (a harness may show its node's counters)."""
        return ""

    def spin_until(self, condition: Callable[[], bool], what: str = "condition", timeout: float = 10.0) -> None:
        spin_until(self.executor, condition, what, timeout, self.describe)

    def spin_for(self, seconds: float) -> None:
        spin_for(self.executor, seconds)

    def close(self) -> None:
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()


TINY = {"behavior.steps": 5, "state.steps": 5, "critic.steps": 5}   # a few steps per phase, for a real checkpoint


def tiny_run_dir(out: pathlib.Path, num_tasks: int = 2) -> pathlib.Path:
    """A real HalfCheetah-Vel run directory (task_00/ ... ) at `out`, a few steps per task at the `test`
    profile (seconds): a checkpoint for the policy to serve."""
    import torch

    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.core.cugro.rollouts import scripted_dataset
    from cugro_ros.core.tasks import reference_tasks
    from cugro_ros.runs.trainer import ContinualTrainer

    torch.set_num_threads(1)
    specs = reference_tasks("halfcheetah_vel", num_tasks, horizon=20)
    ContinualTrainer(load_config("test", TINY), "cugro", out, final=False).run(
        [scripted_dataset(spec, 60, seed=spec.index) for spec in specs])
    return out


def subprocess_env(**extra: str) -> dict[str, str]:
    """This session's ROS_DOMAIN_ID / discovery range (conftest), the install prefix on the ament index,
    unbuffered output, one OpenMP thread unless set."""
    env = dict(os.environ)
    venv = pathlib.Path(sys.prefix)
    env["AMENT_PREFIX_PATH"] = f"{INSTALL_PREFIX}:{venv}"
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("OMP_NUM_THREADS", "1")
    env.update(extra)
    return env
