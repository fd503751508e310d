"""The learner node's parameters and what they resolve to, ROS-free: `LearnerParams` (declared by
ros/nodes/learner.py through ros/parameters.py; its table in docs/interfaces.md is generated from it) and
`check_params`, which judges them as a whole (method, learner profile and overrides, a writable checkpoint
directory that a run of this method and config may continue, dataset roots) and returns the learning
setup. A refusal names the parameter.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Any

from cugro_ros.core.cugro.manifest import CheckpointError
from cugro_ros.core.cugro.methods import METHODS
from cugro_ros.core.parameter_spec import param
from cugro_ros.core.profiles import ConfigError, parse_overrides
from cugro_ros.runs.learn_job import LearnJobError, load_learning_config
from cugro_ros.runs.run_dir import incompatibility, stored_run

MODES = ("datasets", "stream")
# Changing one of these while a task is being learned is refused.
LEARNING_PARAMS = ("method", "config", "config_overrides", "checkpoint_dir", "sequence_length")


@dataclasses.dataclass(frozen=True)
class LearnerParams:
    method: str = param("cugro", "the continual method (core/cugro/methods.py): cugro is the paper's (mu(a | s, k) "
                        "where the profile says so), cugro_paper with mu(a | s) always; multitask is refused (not "
                        "continual)", constraint=" | ".join(name for name, m in METHODS.items() if not m.joint))
    config: str = param("cpu", "learner profile (config/learner_<name>.yaml: test, cpu, paper) or a YAML file")
    config_overrides: tuple[str, ...] = param((), "KEY=VALUE overrides of the profile, e.g. ['critic.steps=500']; a "
                                              "key another key overrides is refused")
    checkpoint_dir: str = param("checkpoints", "run directory: task_NN/ checkpoints and the learner_state.json "
                                "ledger; created, must be writable; an existing one is continued (its method and "
                                "config must match)")
    dataset_roots: tuple[str, ...] = param(("datasets",), "directories inside which dataset paths from messages are "
                                           "accepted")
    mode: str = param("datasets", "datasets: learn announced/requested dataset files; stream: also buffer the task "
                      "and transition topics per task into dataset files and learn those", choices=MODES,
                      read_only=True)
    learn_announced: bool = param(True, "learn the files announced on `dataset` (false: explicit ~/learn requests "
                                  "only)")
    sequence_length: int = param(0, "known number of tasks (0: open-ended); the last one may skip the state model",
                                 bounds=(0, 10**6))
    stream_dir: str = param("", "stream mode: where buffered streams are written ('': CHECKPOINT_DIR/streams)")
    stream_idle_timeout_s: float = param(5.0, "stream mode: a task's stream ends after this long without a "
                                         "transition", bounds=(0.01, 3600.0))
    stream_queue_depth: int = param(10000, "stream mode: KEEP_LAST depth of the RELIABLE transition subscription",
                                    bounds=(1, 10**6), read_only=True)
    progress_period_s: float = param(0.5, "seconds between ~/progress messages", bounds=(0.01, 60.0),
                                     read_only=True)
    diagnostics_period_s: float = param(1.0, "seconds between /diagnostics reports", bounds=(0.01, 3600.0),
                                        read_only=True)
    tensorboard: bool = param(True, "every phase's loss as TensorBoard scalars under CHECKPOINT_DIR/tensorboard/")

    @property
    def run_dir(self) -> Path:
        return Path(self.checkpoint_dir).expanduser().absolute()

    @property
    def stream_path(self) -> Path:
        return Path(self.stream_dir).expanduser().absolute() if self.stream_dir else self.run_dir / "streams"




def check_params(p: LearnerParams, changed: frozenset[str] = frozenset()) -> dict[str, Any]:
    """Validate the parameters as a whole; the reason names the parameter. Returns the resolved learning setup."""
    from cugro_ros.core.cugro.methods import get_method

    try:
        method = get_method(p.method)
    except ValueError as exc:
        raise ConfigError(f"method: {exc}") from None
    if method.joint:
        raise ConfigError("method 'multitask' trains once on every dataset: not a continual method for the node "
                          "(use `cugro train --method multitask`)")
    overrides = parse_overrides(p.config_overrides, "config_overrides")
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
    return {"method": method.name, "config": config, "overrides": overrides}
