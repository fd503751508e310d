"""The learner node's parameters and what they resolve to, ROS-free: `LearnerParams` (declared by
ros/nodes/learner.py, described in docs/pipeline.md) and `check_params`, which judges them as a whole
(method, learner profile and overrides, a writable checkpoint directory that a run of this method and
config may continue, dataset roots) and returns the learning setup. A refusal names the parameter.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.manifest import CheckpointError
from cugro_ros.core.profiles import ConfigError
from cugro_ros.runs.learn_job import LearnJobError, load_learning_config
from cugro_ros.runs.run_dir import incompatibility, stored_run

MODES = ("datasets", "stream")
# Changing one of these while a task is being learned is refused.
LEARNING_PARAMS = ("method", "config", "config_overrides", "checkpoint_dir", "sequence_length")


@dataclasses.dataclass(frozen=True)
class LearnerParams:
    method: str = "cugro"
    config: str = "cpu"
    config_overrides: tuple[str, ...] = ()
    checkpoint_dir: str = "checkpoints"
    dataset_roots: tuple[str, ...] = ("datasets",)
    mode: str = "datasets"
    learn_announced: bool = True
    sequence_length: int = 0
    stream_dir: str = ""
    stream_idle_timeout_s: float = 5.0
    stream_queue_depth: int = 10000
    progress_period_s: float = 0.5
    diagnostics_period_s: float = 1.0
    tensorboard: bool = True

    @property
    def run_dir(self) -> Path:
        return Path(self.checkpoint_dir).expanduser().absolute()

    @property
    def stream_path(self) -> Path:
        return Path(self.stream_dir).expanduser().absolute() if self.stream_dir else self.run_dir / "streams"




def parse_overrides(items: tuple[str, ...]) -> dict[str, Any]:
    from cugro_ros.core.cugro.config import parse_override

    out = {}
    for item in items:
        try:
            key, value = parse_override(item)
        except ConfigError as exc:
            raise ConfigError(f"config_overrides: {exc}") from None
        out[key] = value
    return out


def check_params(p: LearnerParams) -> dict[str, Any]:
    """Validate the parameters as a whole; the reason names the parameter. Returns the resolved learning setup."""
    from cugro_ros.core.cugro.methods import get_method

    if p.mode not in MODES:
        raise ConfigError(f"mode must be one of {list(MODES)}, got '{p.mode}'")
    try:
        method = get_method(p.method)
    except ValueError as exc:
        raise ConfigError(f"method: {exc}") from None
    if method.joint:
        raise ConfigError("method 'multitask' trains once on every dataset: not a continual method for the node "
                          "(use `cugro train --method multitask`)")
    overrides = parse_overrides(p.config_overrides)
    try:
        config = load_learning_config(p.config, overrides)
    except LearnJobError as exc:
        raise ConfigError(f"config/config_overrides: {exc}") from None
    config = method.configure(config)
    if not p.checkpoint_dir:
        raise ConfigError("checkpoint_dir must not be empty")
    try:
        p.run_dir.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=p.run_dir, prefix=".learner-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"checkpoint_dir '{p.checkpoint_dir}' is not a writable directory: "
                          f"{exc.strerror or exc}") from None
    try:
        stored = stored_run(p.run_dir)
    except CheckpointError as exc:
        raise ConfigError(f"checkpoint_dir: {exc}") from None
    if stored is not None:
        problem = incompatibility(f"checkpoint_dir '{p.checkpoint_dir}'", *stored, method.name, config.to_dict())
        if problem:
            raise ConfigError(f"{problem}: use another checkpoint_dir")
    if not any(r for r in p.dataset_roots):
        raise ConfigError("dataset_roots must name at least one directory")
    if not 0.01 <= p.stream_idle_timeout_s <= 3600.0:
        raise ConfigError(f"stream_idle_timeout_s must be in [0.01, 3600], got {p.stream_idle_timeout_s}")
    return {"method": method.name, "config": config, "overrides": overrides}
