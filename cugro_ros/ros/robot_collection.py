"""The collector node on a robot (its `io_mapping`): the agent answers each fresh observation of the robot's
standard topics with a command, and learns from the transitions that the observations, its commands as the
robot receives them, the rewards and the episode ends make (runs/robot_collection.py). After
`steps_per_task` transitions the dataset is saved and reported on ~/done, as in lockstep."""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.node import Node

from cugro_ros.runs.collect import save_dataset
from cugro_ros.runs.lockstep_collection import CollectorParams, robot_task
from cugro_ros.runs.robot_collection import RobotCollection


class RobotCollector:
    def __init__(self, node: Node, p: CollectorParams, config, report: Callable[[dict[str, Any]], None]):
        from cugro_ros.ros.standard_io import StandardIO

        mapping, spec = robot_task(p)
        self.node, self.params, self.report = node, p, report
        self.collection = RobotCollection(mapping, spec, config, p.seed)
        self.rejected: Counter[str] = Counter()
        self.io = StandardIO(node, mapping, self._decide, self.rejected, on_message=self.collection.feed)
        self.io.subscribe_others(self.collection.feed)
        self.over = False
        node.get_logger().info(f"collecting {spec.describe()} on the robot: {self.io.describe()}; "
                               f"{config.steps} transitions, {config.warmup_steps} warm-up")

    def _decide(self, obs: np.ndarray, _start: float) -> None:
        action = self.collection.act(obs)
        if action is not None:
            self.io.publish(action)

    def poll(self) -> None:
        """Once the task's transitions are in: save, report, done."""
        if self.over or not self.collection.done:
            return
        self.over = True
        dataset = self.collection.finish()
        path = os.path.abspath(save_dataset(dataset, self.params.output_dir)) if self.params.output_dir else ""
        robot = dataset.metadata["robot"]
        self.report({"task": dataset.spec.to_dict(), "transitions": len(dataset), "path": path,
                     "behavior_return": dataset.behavior_return, "random_return": dataset.random_return,
                     "dropped": {k: v for k, v in robot["dropped"].items() if v}, "decisions": robot["decisions"],
                     "rejected_inputs": dict(self.rejected)})
        self.node.get_logger().info(f"task {dataset.spec.describe()} done on the robot: {len(dataset)} transitions, "
                                    f"mean episode return {dataset.behavior_return:.1f}"
                                    + (f" -> {path}" if path else ""))
