"""Nodes started the way `ros2 run` / `ros2 launch` start them: installed executables in processes of their own.

`NodeProcess` sources the colcon install and execs `install/cugro_ros/lib/cugro_ros/<exe>` with ROS
arguments, in a working directory of the test's choosing (launch starts every node in its own), and
stops it as launch does on Ctrl-C: the terminal's SIGINT to the whole group, then launch's own SIGINT.
"""

from __future__ import annotations

import pathlib
import signal
import sys
import time

from helpers import ROOT, subprocess_env  # noqa: F401  (re-exported for the tests that import it from here)
from ros_tools import Command

INSTALL_LIB = ROOT / "install" / "cugro_ros" / "lib" / "cugro_ros"


class NodeProcess(Command):
    def __init__(self, executable: str, *ros_args: str, cwd: pathlib.Path, log: pathlib.Path):
        assert (INSTALL_LIB / executable).exists(), f"{INSTALL_LIB / executable} missing: run scripts/setup.sh"
        self.name = executable
        # A process group of its own, as a terminal gives a command: Ctrl-C reaches the node and its children.
        super().__init__(" ".join([str(INSTALL_LIB / executable), "--ros-args", *ros_args]), cwd, log,
                         prelude=f". {ROOT / 'install' / 'local_setup.bash'} && ")

    def interrupt_like_launch(self, gap_s: float = 0.05) -> None:
        """Ctrl-C under `ros2 launch`: the terminal's SIGINT to the process group (the node and, for the
        learner, its worker), then launch's own SIGINT to the node."""
        if self.alive():
            self.interrupt()
            time.sleep(gap_s)
        if self.alive():
            self.proc.send_signal(signal.SIGINT)

    def kill(self) -> None:
        """`kill -9` of the node (its children notice: the learner's worker dies with its parent)."""
        if self.alive():
            self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop_and_check_clean(self, timeout: float = 20.0) -> None:
        """Interrupt as launch does; the node must exit 0 with no traceback."""
        self.interrupt_like_launch()
        code = self.wait(timeout)
        out = self.output()
        assert code == 0, f"{self.name} exited with {code}:\n{out[-3000:]}"
        assert "Traceback" not in out, f"{self.name} printed a traceback:\n{out[-3000:]}"


def launch_file_nodes(launch_file: pathlib.Path, **arguments: str) -> list[dict]:
    """The keyword arguments of every `launch_ros.actions.Node` the launch file starts, with `arguments`
    as its launch arguments (`ros2 launch ... profile:=test`). The few names of launch and launch_ros the
    file uses are stood in for, so that these tests run where launch is not installed too: the file itself
    runs, unchanged (test/test_launch_file.py runs it under the real `ros2 launch`)."""
    import importlib.util
    import types

    class Node:
        def __init__(self, **kwargs):
            self.kwargs = kwargs

    class LaunchConfiguration:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    class DeclareLaunchArgument:
        def __init__(self, name, default_value="", description=""):
            self.name, self.default_value = name, default_value

    class OpaqueFunction:
        def __init__(self, function):
            self.function = function

    class LaunchDescription:
        def __init__(self, entities):
            self.entities = entities

    class Unused:   # actions and events only a node's exit creates (on_exit): never built here
        def __init__(self, *args, **kwargs):
            raise AssertionError("a stand-in for an action launch runs on a node's exit was built")

    fakes = {name: types.ModuleType(name) for name in ("launch", "launch.actions", "launch.substitutions",
                                                       "launch.events", "launch.events.process", "launch_ros",
                                                       "launch_ros.actions")}
    fakes["launch"].LaunchDescription = LaunchDescription
    fakes["launch.actions"].DeclareLaunchArgument = DeclareLaunchArgument
    fakes["launch.actions"].OpaqueFunction = OpaqueFunction
    fakes["launch.actions"].EmitEvent = fakes["launch.actions"].LogInfo = Unused
    fakes["launch.events"].Shutdown = fakes["launch.events.process"].ProcessExited = Unused
    fakes["launch.substitutions"].LaunchConfiguration = LaunchConfiguration
    fakes["launch_ros.actions"].Node = Node
    saved = {name: sys.modules.get(name) for name in fakes}
    sys.modules.update(fakes)
    try:
        spec = importlib.util.spec_from_file_location("continual_launch", launch_file)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        description = module.generate_launch_description()
        context = {e.name: e.default_value for e in description.entities if isinstance(e, DeclareLaunchArgument)}
        context.update(arguments)
        nodes = []
        for entity in description.entities:
            if isinstance(entity, OpaqueFunction):
                nodes += [n.kwargs for n in entity.function(context)]
        return nodes
    finally:
        for name, module in saved.items():
            if module is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = module


def ros_args_of_launch_node(kwargs: dict) -> list[str]:
    """The command-line equivalent of a launch Node: name, namespace, remappings, parameter files."""
    args = ["-r", f"__node:={kwargs['name']}"]
    if kwargs.get("namespace"):
        args += ["-r", f"__ns:=/{kwargs['namespace'].lstrip('/')}"]
    for src, dst in kwargs.get("remappings") or ():
        args += ["-r", f"{src}:={dst}"]
    for params in kwargs.get("parameters") or ():
        if isinstance(params, dict):   # launch_ros passes a dict as `-p name:=value` (through a temp file)
            for key, value in params.items():
                args += ["-p", f"{key}:={str(value).lower() if isinstance(value, bool) else value}"]
        else:
            args += ["--params-file", str(params)]
    return args
