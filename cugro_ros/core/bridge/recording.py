"""A robot's live messages -> one task's dataset file, written as the transitions come (the robot_recorder node).

The same alignment rule as `cugro dataset import` (transitions.py, docs/mapping.md), and the recorder's
file format and crash safety: the file is written chunk by chunk (DatasetWriter), `flush()` closes the
open chunk (the node calls it every flush_period_s), so a killed process loses at most that much and
`cugro dataset recover` finishes the file; `finish()` writes the summary.

Returns: as for an imported bag, behavior_return is the mean return of the recorded episodes (what the
robot's behaviour scored) and random_return is unknown (NaN) unless given.
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from cugro_ros.core.bridge.mapping import IOMapping, MappingError
from cugro_ros.core.bridge.transitions import Transition, TransitionAssembler
from cugro_ros.core.data.cdr import encode_transitions, transition_cdr
from cugro_ros.core.data.dataset_format import DatasetWriter
from cugro_ros.core.tasks import TaskSpec, env_dims
from cugro_ros.core.transition import TransitionLayout


def check_fits(mapping: IOMapping, spec: TaskSpec) -> tuple[int, int]:
    """The task's (observation, action) sizes, which the mapping must give; MappingError naming both."""
    dims = env_dims(spec)
    if dims != (mapping.observation_size, mapping.action_size):
        raise MappingError(f"{mapping.source}: the mapping gives observation/action sizes {mapping.observation_size}"
                           f"/{mapping.action_size}; task {spec.describe()} has {dims[0]}/{dims[1]}")
    if mapping.reward is None:
        raise MappingError(f"{mapping.source}: reward: required to make a dataset (a topic or a function)")
    return dims


class RobotRecording:
    """Feed it the robot's messages in arrival order; it writes every transition they make."""

    def __init__(self, mapping: IOMapping, spec: TaskSpec, path: str | os.PathLike, *, max_transitions: int = 0,
                 random_return: float | None = None):
        obs_dim, act_dim = check_fits(mapping, spec)
        self.layout = TransitionLayout(obs_dim, act_dim)
        self._cdr = transition_cdr(self.layout)
        self.max_transitions = max_transitions
        self.random_return = random_return
        self.assembler = TransitionAssembler(mapping, on_transition=self._write)
        self.writer = DatasetWriter(path, spec, source="robot_recorder")
        self.writer.write_task()
        self._episode_returns: dict[int, float] = {}

    @property
    def written(self) -> int:
        return self.writer.count

    @property
    def full(self) -> bool:
        return 0 < self.max_transitions <= self.writer.count

    def feed(self, topic: str, msg: Any, stamp_s: float) -> None:
        if not self.full:
            self.assembler.feed(topic, msg, stamp_s)

    def _write(self, t: Transition) -> None:
        if self.full:
            return
        row = self.layout.pack(seq=self.writer.count, episode=t.episode, step=t.step, obs=t.obs, action=t.action,
                               reward=t.reward, next_obs=t.next_obs, terminated=t.terminated, truncated=t.truncated)
        self.writer.write_rows(encode_transitions(self._cdr, row[None, :]), np.array([int(t.time_s * 1e9)]))
        self._episode_returns[t.episode] = self._episode_returns.get(t.episode, 0.0) + t.reward

    def flush(self) -> None:
        self.writer.flush()

    def finish(self) -> dict[str, Any]:
        """Settle the steps still open, write the summary; returns the file's summary with the counts."""
        counts = self.assembler.finish()
        returns = list(self._episode_returns.values())
        self.writer.set_returns(float(np.mean(returns)) if returns else math.nan,
                                math.nan if self.random_return is None else self.random_return)
        return self.writer.finish({"recording": counts})

    def abandon(self) -> None:
        self.writer.abandon()
