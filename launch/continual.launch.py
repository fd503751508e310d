"""The continual pipeline's nodes, for users with launch_ros: the same nodes and parameter file as `cugro pipeline`.

    ros2 launch cugro_ros continual.launch.py                          # config/pipeline_default.yaml
    ros2 launch cugro_ros continual.launch.py profile:=quick           # config/pipeline_quick.yaml
    ros2 launch cugro_ros continual.launch.py params_file:=/path/to/my_pipeline.yaml
    ros2 launch cugro_ros continual.launch.py namespace:=robot1        # /robot1/simulator, /robot1/clock, ...
    ros2 launch cugro_ros continual.launch.py use_sim_time:=true       # every node but the simulators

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

A node that exits with a non-zero code (a refused parameter, a failed start-up) stops the whole launch
with its name and code as the reason, and `ros2 launch` exits 1: a pipeline missing a node would
otherwise run on and never learn.

`namespace` moves every node, and /clock and /diagnostics, under it (as `cugro pipeline --namespace`),
so two pipelines share a ROS domain without crosstalk; the nodes then read a copy of the parameter file
with its sections under the namespace (a section matches a node's full name), written to a temp file.
"""

from __future__ import annotations

import os
import tempfile

import yaml
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, LogInfo, OpaqueFunction
from launch.events import Shutdown
from launch.events.process import ProcessExited
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

# the one node table and its naming rules, shared with `cugro pipeline`
from cugro_ros.runs.topology import NODES, namespaced_parameters, node_namespace, pipeline_namespace, remappings
from launch import LaunchDescription

PACKAGE = "cugro_ros"


def _params_file(context) -> str:
    explicit = LaunchConfiguration("params_file").perform(context)
    if explicit:
        return explicit
    profile = LaunchConfiguration("profile").perform(context)
    return os.path.join(get_package_share_directory(PACKAGE), "config", f"pipeline_{profile}.yaml")


def _namespaced_params_file(params: str, namespace: str) -> str:
    with open(params) as f:
        data = yaml.safe_load(f)
    fd, path = tempfile.mkstemp(prefix="cugro_pipeline_", suffix=".yaml")
    with os.fdopen(fd, "w") as f:
        yaml.safe_dump(namespaced_parameters(data, namespace), f, sort_keys=False)
    return path


def _nodes(context, *args, **kwargs):
    params = _params_file(context)
    if not os.path.isfile(params):
        raise RuntimeError(f"pipeline profile {params} does not exist")
    namespace = pipeline_namespace(LaunchConfiguration("namespace").perform(context))
    if namespace:
        params = _namespaced_params_file(params, namespace)
    sim_time = LaunchConfiguration("use_sim_time").perform(context).lower() in ("true", "1", "yes")
    common = {"package": PACKAGE, "output": "screen", "emulate_tty": True, "on_exit": _stop_on_failure}
    return [Node(executable=n.executable, name=n.name, namespace=node_namespace(n, namespace) or None,
                 remappings=remappings(n, namespace),
                 parameters=[params] + ([{"use_sim_time": True}] if sim_time and not n.publishes_clock else []),
                 **common) for n in NODES]


def _stop_on_failure(event: ProcessExited, context):
    """A node that failed takes the launch down with it, saying which; a clean exit (0) changes nothing."""
    if event.returncode == 0:
        return None
    reason = (f"{event.action.name} exited with code {event.returncode}; the pipeline cannot go on without it "
              "(its output above says why)")
    return [LogInfo(msg=f"stopping the launch: {reason}"), EmitEvent(event=Shutdown(reason=reason)),
            OpaqueFunction(function=_fail_launch)]


def _fail_launch(context, *args, **kwargs):
    """`ros2 launch` exits 1, not 0, once a node has failed."""
    raise RuntimeError("a node of the pipeline failed (see 'stopping the launch' above)")


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("profile", default_value="default",
                              description="pipeline profile: config/pipeline_<profile>.yaml (default, quick, test)"),
        DeclareLaunchArgument("params_file", default_value="",
                              description="a pipeline parameter file (overrides `profile`)"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="ROS namespace of the whole pipeline, /clock and /diagnostics included"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="every node but the simulators follows the simulator's /clock"),
        OpaqueFunction(function=_nodes),
    ])
