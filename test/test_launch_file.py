"""launch/continual.launch.py under launch_testing: ros2 launch's own machinery starts the file (test
profile, in a namespace of its own, from a scratch working directory for the profile's relative paths)
and every node's first status arrives on /<namespace>/diagnostics; after launch's SIGINT every node
exits 0.

Needs launch, launch_ros and launch_testing (the apt path: ros-jazzy-launch-testing-ros). On the pip
path they cannot be installed (launch_ros needs composition_interfaces, which has no wheel), so the
module is skipped with that reason; test/test_outside_clients.py starts the launch file's nodes (its
own Node list, read by running the file) as launch would, and `cugro pipeline` is the tested entry point.
"""

from __future__ import annotations

import os
import tempfile
import time
import unittest

import pytest

REASON = ("launch_ros / launch_testing are not installed (pip path: launch_ros needs composition_interfaces, "
          "which has no wheel); test_outside_clients.py starts the launch file's nodes as launch would")
pytest.importorskip("launch_testing", reason=REASON)
pytest.importorskip("launch_ros", reason=REASON)

import launch_testing.actions  # noqa: E402
import launch_testing.asserts  # noqa: E402
import rclpy  # noqa: E402
from ament_index_python.packages import get_package_share_directory  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from launch.actions import IncludeLaunchDescription  # noqa: E402
from launch.launch_description_sources import PythonLaunchDescriptionSource  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

from cugro_ros.runs.topology import NODES, node_namespace  # noqa: E402
from launch import LaunchDescription  # noqa: E402

NAMESPACE = "launch_test"
EXPECTED = {f"{node_namespace(n, NAMESPACE)}/{n.name}" for n in NODES}


@pytest.mark.launch_test
def generate_test_description():
    os.chdir(tempfile.mkdtemp(prefix="cugro_launch_test_"))   # the profile's relative paths land here
    launch_file = os.path.join(get_package_share_directory("cugro_ros"), "launch", "continual.launch.py")
    return LaunchDescription([
        IncludeLaunchDescription(PythonLaunchDescriptionSource(launch_file),
                                 launch_arguments={"profile": "test", "namespace": NAMESPACE}.items()),
        launch_testing.actions.ReadyToTest(),
    ])


class TestEveryNodeReports(unittest.TestCase):
    def test_every_node_publishes_its_first_diagnostics(self):
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            node = rclpy.create_node("launch_test_observer", context=context)
            seen: set[str] = set()
            node.create_subscription(DiagnosticArray, f"/{NAMESPACE}/diagnostics",
                                     lambda msg: seen.update(s.name for s in msg.status), 50)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            deadline = time.monotonic() + 120
            while not EXPECTED <= seen and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.2)
            self.assertLessEqual(EXPECTED, seen, f"no diagnostics from {sorted(EXPECTED - seen)}")
        finally:
            context.try_shutdown()


@launch_testing.post_shutdown_test()
class TestEveryNodeExitsCleanly(unittest.TestCase):
    def test_exit_codes(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)   # every node exits 0 on launch's SIGINT
