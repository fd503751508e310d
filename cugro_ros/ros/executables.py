"""The installed node executables (`ros2 run cugro_ros <exe>`, setup.py's console_scripts).

Each one makes a Ctrl-C during start-up a clean stop before it imports its node module: importing
rclpy, torch and MuJoCo takes a second or two, and a SIGINT in that window (the terminal's Ctrl-C
right after `ros2 launch`, or launch stopping every node because one failed) raised KeyboardInterrupt
wherever the import was: a traceback and exit -2, or, inside a pybind11 module's initialisation,
`ImportError: initialization failed` (reproduced with `import mujoco` interrupted after 0.1 s). Nothing
is open yet then, so the process just ends with exit code 0. `common.run_node` installs the node's own
handler before rclpy.init(), which takes over from this one.
"""

from __future__ import annotations

import importlib
import os
import signal


def _stop_during_start_up(signum, frame) -> None:
    os._exit(0)


def _run(node: str) -> int:
    signal.signal(signal.SIGINT, _stop_during_start_up)
    return importlib.import_module(f"cugro_ros.ros.nodes.{node}").main()


def simulator() -> int:
    return _run("simulator")


def collector() -> int:
    return _run("collector")


def recorder() -> int:
    return _run("recorder")


def learner() -> int:
    return _run("learner")


def policy() -> int:
    return _run("policy")


def robot_recorder() -> int:
    return _run("robot_recorder")
