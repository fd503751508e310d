"""The robot_recorder node's parameters and set-up, ROS-free: which mapping, which task, which file.

The node (ros/nodes/robot_recorder.py) subscribes and feeds; everything it is told is checked here,
once, at start-up (its parameters are read-only: a recording is one task's file).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from cugro_ros.core.bridge.mapping import IOMapping, MappingError, load_mapping
from cugro_ros.core.bridge.recording import RobotRecording, check_fits
from cugro_ros.core.parameter_spec import param
from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.task_sequence import load_task_file
from cugro_ros.core.tasks import TaskSpec, TaskSpecError


@dataclasses.dataclass(frozen=True)
class RobotRecorderParams:
    io_mapping: str = param("", "the mapping file (docs/mapping.md): observation sources, the action topic, the "
                                "reward and the episode end; relative to the working directory", read_only=True)
    task_file: str = param("", "a task file whose task the data belong to (a robot family: observation_size, "
                               "action_low, action_high); relative to the working directory", read_only=True)
    task_index: int = param(0, "which task of task_file", bounds=(0, 10_000), read_only=True)
    output_dir: str = param("datasets", "directory of the dataset file (created if missing)", read_only=True)
    max_transitions: int = param(0, "finish the file after this many transitions (0: when the node stops)",
                                 bounds=(0, 10**9), read_only=True)
    exit_when_done: bool = param(True, "exit once max_transitions are written", read_only=True)
    flush_period_s: float = param(1.0, "seconds between chunk flushes: what a killed node can lose at most",
                                  bounds=(0.01, 3600.0), read_only=True)
    queue_depth: int = param(100, "subscription history depth per topic (reliable: a burst beyond it is lost "
                                  "and shows as dropped steps)", bounds=(1, 100_000), read_only=True)
    diagnostics_period_s: float = param(1.0, "seconds between /diagnostics reports", bounds=(0.01, 3600.0),
                                        read_only=True)


@dataclasses.dataclass(frozen=True)
class RobotRecorderSetup:
    mapping: IOMapping
    spec: TaskSpec
    path: Path


def read_mapping(path: str, parameter: str = "io_mapping") -> IOMapping:
    """The mapping file a parameter names (relative: to the working directory); ConfigError naming both."""
    file = Path(path).expanduser()
    if not file.is_file():
        raise ConfigError(f"{parameter}: mapping file '{path}' not found (working directory {Path.cwd()})")
    try:
        return load_mapping(file)
    except MappingError as exc:
        raise ConfigError(f"{parameter}: {exc}") from None


def load_robot_task(io_mapping: str, task_file: str, task_index: int) -> tuple[IOMapping, TaskSpec]:
    """The mapping and the task a robot's data belong to, checked against each other (the robot_recorder's
    and the robot collector's parameters); ConfigError naming the parameter."""
    for name, value in (("io_mapping", io_mapping), ("task_file", task_file)):
        if not value:
            raise ConfigError(f"{name} is required")
    if not Path(task_file).is_file():
        raise ConfigError(f"task_file: '{task_file}' not found (working directory {Path.cwd()})")
    mapping = read_mapping(io_mapping)
    try:
        tasks = load_task_file(task_file)
    except TaskSpecError as exc:
        raise ConfigError(f"task_file: {exc}") from None
    if task_index >= len(tasks):
        raise ConfigError(f"task_index {task_index}: {task_file} has {len(tasks)} task(s)")
    spec = tasks[task_index]
    try:
        check_fits(mapping, spec)
    except (MappingError, TaskSpecError) as exc:
        raise ConfigError(f"io_mapping/task_file: {exc}") from None
    return mapping, spec


def check_robot_recorder(p: RobotRecorderParams, changed: frozenset[str]) -> RobotRecorderSetup:
    """The parameters' mapping, task and file (the start-up check: every parameter is read-only)."""
    mapping, spec = load_robot_task(p.io_mapping, p.task_file, p.task_index)
    name = f"task{spec.index:03d}_{spec.family}_{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    return RobotRecorderSetup(mapping, spec, Path(p.output_dir) / name)


def open_recording(setup: RobotRecorderSetup, p: RobotRecorderParams) -> RobotRecording:
    setup.path.parent.mkdir(parents=True, exist_ok=True)
    return RobotRecording(setup.mapping, setup.spec, setup.path, max_transitions=p.max_transitions)
