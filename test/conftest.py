"""Session fixtures: every test run keeps DDS on loopback, in a ROS domain of its own.

This runs at import time, before any test module can import rclpy, so no participant is ever
created with the default (multicast, domain 0) settings.
"""

from __future__ import annotations

import os
import signal

import pytest

from cugro_ros.ros.env import isolate_ros_env

isolate_ros_env(keep_domain=False)
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    return int(os.environ["ROS_DOMAIN_ID"])


@pytest.fixture(scope="session", autouse=True)
def _no_ros2_daemon_left():
    """The first `ros2 topic` / `ros2 param` / `ros2 node` command of a test starts ros2cli's daemon for
    this session's domain, and it outlives the session: stopped when the session ends."""
    yield
    import shutil
    import subprocess

    from helpers import subprocess_env

    if shutil.which("ros2"):
        subprocess.run(["ros2", "daemon", "stop"], env=subprocess_env(), capture_output=True, timeout=30,
                       check=False)


@pytest.fixture
def rclpy_context():
    """A fresh rclpy Context per test; shut down afterwards even if the test fails."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()


@pytest.fixture(autouse=True)
def _sigint_handler_restored():
    """common.run_node leaves SIGINT ignored (a node's process is exiting); an in-process test gets Ctrl-C back."""
    yield
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        signal.signal(signal.SIGINT, signal.default_int_handler)
