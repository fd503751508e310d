"""The continual pipeline's nodes, for users with launch_ros: the same nodes and parameter file as `cugro pipeline`.

    ros2 launch cugro_ros continual.launch.py                          # config/pipeline_default.yaml
    ros2 launch cugro_ros continual.launch.py profile:=quick           # config/pipeline_quick.yaml
    ros2 launch cugro_ros continual.launch.py params_file:=/path/to/my_pipeline.yaml

Nodes (every one gets `--params-file <profile>`; see docs/pipeline.md):

    /simulator, /collector, /recorder, /learner     collect -> record -> learn at each task switch
    /eval/simulator, /eval/policy                   the policy served in closed loop; it hot-reloads
                                                    every checkpoint the learner announces on /checkpoint

The sequence runs by itself over the topics: the collector asks /simulator for the next task after
each one, the recorder announces each finished file, the learner learns it and announces the
checkpoint, the policy node loads it. What `cugro pipeline` adds on top is the evaluation schedule
(it drives /eval/simulator through every seen task after each checkpoint), the printed score matrix,
results.json and the plots, and the end of the sequence (it stops the nodes after the last
evaluation; under launch, Ctrl-C does that, and every node exits 0). The recorder finishes and
announces each task's file on the collector's report, the last one included, so every task is
learned under launch too. Paths in the profile are relative to the working directory of the launch;
announced paths are absolute. test/test_outside_clients.py starts these nodes as launch does.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from cugro_ros.runs.topology import NODES  # the one node table, shared with `cugro pipeline`
from launch import LaunchDescription

PACKAGE = "cugro_ros"


def _params_file(context) -> str:
    explicit = LaunchConfiguration("params_file").perform(context)
    if explicit:
        return explicit
    profile = LaunchConfiguration("profile").perform(context)
    return os.path.join(get_package_share_directory(PACKAGE), "config", f"pipeline_{profile}.yaml")


def _nodes(context, *args, **kwargs):
    params = _params_file(context)
    if not os.path.isfile(params):
        raise RuntimeError(f"pipeline profile {params} does not exist")
    common = {"package": PACKAGE, "output": "screen", "emulate_tty": True, "parameters": [params]}
    return [Node(executable=n.executable, name=n.name, namespace=n.namespace or None,
                 remappings=list(n.remaps), **common) for n in NODES]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("profile", default_value="default",
                              description="pipeline profile: config/pipeline_<profile>.yaml (default, quick, test)"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="a pipeline parameter file (overrides `profile`)"),
        OpaqueFunction(function=_nodes),
    ])
