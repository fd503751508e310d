"""Collecting on a robot: the behaviour agent acts on the robot's standard topics and learns from the
transitions they make, paired by the alignment rule of the robot_recorder and `cugro dataset import`
(core/bridge/transitions.py). ROS-free; the collector node with `io_mapping` drives it.

A robot cannot be reset to evaluate the agent as a simulator can: the dataset's behavior_return is the
mean return of the episodes the agent played while it learned (the data's own), and its random_return
is unknown (NaN: normalised scores read n/a).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from cugro_ros.core.bridge.mapping import IOMapping
from cugro_ros.core.bridge.recording import check_fits
from cugro_ros.core.bridge.transitions import Transition, TransitionAssembler
from cugro_ros.core.data.dataset import Dataset
from cugro_ros.core.tasks import TaskSpec, action_bounds
from cugro_ros.runs.collect import CollectConfig, build_loop, finish_dataset, task_seed


class RobotCollection:
    """One task on a robot: `act` on each decision, `feed` every message, `finish` once `done`."""

    def __init__(self, mapping: IOMapping, spec: TaskSpec, config: CollectConfig, seed: int):
        obs_dim, act_dim = check_fits(mapping, spec)
        low, high = (np.asarray(b, dtype=np.float64) for b in action_bounds(spec))
        self.spec, self.config, self.seed = spec, config, seed
        self.loop = build_loop(spec, config, task_seed(seed, spec.index), obs_dim, act_dim, low, high)
        self.assembler = TransitionAssembler(mapping, on_transition=self._learn)
        self.counts = {"decisions": 0, "non_finite_actions": 0}
        self.started = time.perf_counter()
        self.done = False

    def act(self, obs: np.ndarray) -> np.ndarray | None:
        """The agent's action for a fresh observation (None once done, or when it is not finite: counted)."""
        if self.done:
            return None
        action = self.loop.act(obs)
        if not np.all(np.isfinite(action)):
            self.counts["non_finite_actions"] += 1
            return None
        self.counts["decisions"] += 1
        return action

    def feed(self, topic: str, msg: Any, stamp_s: float) -> None:
        if not self.done:
            self.assembler.feed(topic, msg, stamp_s)

    def _learn(self, t: Transition) -> None:
        if self.done:
            return
        self.loop.observe(t)          # the bridge's Transition has every field AgentLoop stores
        self.done = self.loop.steps >= self.config.steps

    def finish(self) -> Dataset:
        """The dataset of the transitions learned from, with the alignment counts in its metadata."""
        counts = self.assembler.finish()       # (idempotent) the steps still open are settled
        played = self.loop.stats.episode_returns or [self.loop.stats.episode_return]
        return finish_dataset(self.spec, self.loop, self.config, self.seed, time.perf_counter() - self.started,
                              source="collector (robot)", returns=(list(map(float, played)), [math.nan]),
                              extra={"robot": {**counts, **self.counts}})
