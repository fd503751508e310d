"""The continual pipeline's ROS-free parts: its profile (one ROS parameter file) and its score matrix.

A pipeline profile (config/pipeline_<name>.yaml) is an ordinary ROS 2 parameter file, so the
launch file and `cugro pipeline` start the nodes with the same file (`--ros-args --params-file`):

    pipeline:            ros__parameters: out_dir, eval_episodes, timeouts (read by `cugro pipeline`)
    simulator:           ros__parameters: the task sequence the collector gathers data on
    collector:           ros__parameters: the behavior agent (profile, steps per task, seed)
    recorder:            ros__parameters
    learner:             ros__parameters: method, learner config profile, overrides
    eval:
      simulator:         ros__parameters: the evaluation simulator (same tasks; `seed` = episode seeds)
      policy:            ros__parameters

`ScoreBoard` collects the closed-loop evaluation rows (row i: after learning task i, every task
j <= i) and turns them into the results document of `core.evaluation.report` (same schema as
`cugro train --evaluate`), its printed matrix and its plots.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from cugro_ros.core.profiles import ConfigError, build_dataclass, find_profile
from cugro_ros.runs.topology import NODE_SECTIONS

SEQUENCE_KEYS = ("task_file", "family", "num_tasks", "sample_seed", "horizon")


@dataclass
class PipelineSettings:
    """The `pipeline:` section (read by `cugro pipeline` only; no node is named `pipeline`)."""

    description: str = ""
    out_dir: str = "runs/pipeline"
    eval_episodes: int = 5
    status_period_s: float = 10.0
    stall_timeout_s: float = 600.0       # abort when nothing progresses for this long
    node_start_timeout_s: float = 60.0
    stop_timeout_s: float = 30.0         # per node, after SIGINT, before SIGKILL
    final_returns_wait_s: float = 1.0    # after the last task's report, before the recorder is stopped
    tensorboard: bool = True             # learner losses and the score matrix under RUN/tensorboard/


@dataclass
class PipelineProfile:
    path: Path
    data: dict[str, Any]
    settings: PipelineSettings = field(default_factory=PipelineSettings)
    edited: bool = False          # `data` differs from the file: the nodes get a copy (coordinator.params_file)

    @property
    def name(self) -> str:
        return self.path.stem.removeprefix("pipeline_")

    def params(self, node: str) -> dict[str, Any]:
        section: Any = self.data
        for key in NODE_SECTIONS[node]:
            section = section.get(key, {}) if isinstance(section, dict) else {}
        values = section.get("ros__parameters", {}) if isinstance(section, dict) else {}
        return dict(values or {})


def resolve_profile(name_or_path: str | os.PathLike) -> Path:
    """A profile name (`quick` -> config/pipeline_quick.yaml) or a YAML path (`core.profiles`)."""
    return find_profile("pipeline", name_or_path)


def load_profile(path: str | os.PathLike) -> PipelineProfile:
    """Read and check a pipeline profile; raises ConfigError naming the file and the key."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"pipeline profile {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a ROS parameter file is a mapping of node names")
    profile = PipelineProfile(path.resolve(), data)
    for node, keys in NODE_SECTIONS.items():
        section: Any = data
        for key in keys:
            section = section.get(key) if isinstance(section, dict) else None
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ConfigError(f"{path}: missing section {'/'.join(keys)}: ros__parameters (node {node})")
    settings = data.get("pipeline", {}).get("ros__parameters", {}) if isinstance(data.get("pipeline"), dict) else {}
    profile.settings = build_dataclass(PipelineSettings, settings or {}, str(path), "pipeline")
    if profile.settings.eval_episodes < 1:
        raise ConfigError(f"{path}: 'pipeline.eval_episodes' must be >= 1")
    collect, evaluate = profile.params("simulator"), profile.params("eval_simulator")
    for key in SEQUENCE_KEYS:
        if collect.get(key) != evaluate.get(key):
            raise ConfigError(f"{path}: simulator.{key} ({collect.get(key)!r}) and eval/simulator.{key} "
                               f"({evaluate.get(key)!r}) differ: both simulators must run the same task sequence")
    if collect.get("mode", "lockstep") != "lockstep" or evaluate.get("mode", "lockstep") != "lockstep":
        raise ConfigError(f"{path}: both simulators must run in lockstep mode for the pipeline")
    return profile


def learner_config(profile: PipelineProfile):
    """The learner node's config as the node builds it (its `config` profile under its `config_overrides`), so
    that `cugro pipeline` refuses a bad one, e.g. a key another key overrides, before any node starts."""
    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.core.profiles import parse_overrides
    from cugro_ros.runs.learner_setup import LearnerParams

    params = profile.params("learner")
    try:
        overrides = parse_overrides(params.get("config_overrides") or (), "config_overrides")
        return load_config(params.get("config", LearnerParams.config), overrides)
    except ConfigError as exc:
        raise ConfigError(f"{profile.path}: learner config/config_overrides: {exc}") from None


def with_task_file(profile: PipelineProfile, task_file: str | os.PathLike, num_tasks: int) -> PipelineProfile:
    """The profile running `task_file`'s `num_tasks` tasks: both simulators' task sequence is the file (its
    own horizon; the profile's family, num_tasks, sample_seed and horizon are dropped, not left beside it),
    the collector stops after the file's tasks and the learner knows the sequence's length."""
    data = yaml.safe_load(yaml.safe_dump(profile.data))   # a deep copy
    for node in ("simulator", "eval_simulator"):
        params = _node_params(data, node)
        for key in SEQUENCE_KEYS:
            params.pop(key, None)
        params["task_file"] = str(Path(task_file).resolve())
    _node_params(data, "collector")["max_tasks"] = num_tasks
    _node_params(data, "learner")["sequence_length"] = num_tasks
    return PipelineProfile(profile.path, data, profile.settings, edited=True)


def _node_params(data: dict[str, Any], node: str) -> dict[str, Any]:
    section: Any = data
    for key in NODE_SECTIONS[node]:
        section = section[key]
    return section["ros__parameters"]


# --------------------------------------------------------------------------------------------
# Scores


def _score(ret: float, random_return: float, behavior_return: float) -> float | None:
    from cugro_ros.core.evaluation.metrics import normalized_score

    return normalized_score(ret, random_return, behavior_return)


@dataclass
class ScoreBoard:
    """Closed-loop evaluation rows, in the shape `core.evaluation.report.method_result` takes."""

    method: str
    num_tasks: int
    rows: dict[int, dict[str, Any]] = field(default_factory=dict)

    def add_row(self, position: int, tasks: Sequence[int], episode_returns: Sequence[Sequence[float]],
                references: Sequence[tuple[float, float]], seconds: Sequence[float], extra: Mapping[str, Any]) -> dict:
        """Row `position`: per evaluated task its episode returns; references[k] = (random, behavior) returns."""
        returns = [float(sum(r) / len(r)) for r in episode_returns]
        scores = [_score(ret, *references[k]) for ret, k in zip(returns, tasks, strict=True)]
        row = {"tasks": list(tasks), "returns": returns, "scores": scores,
               "episode_returns": [list(map(float, r)) for r in episode_returns], "seconds": list(seconds), **extra}
        self.rows[position] = row
        return row

    def matrix(self, key: str = "scores") -> list[list[float | None]]:
        out: list[list[float | None]] = [[None] * self.num_tasks for _ in range(self.num_tasks)]
        for i, row in self.rows.items():
            for col, k in enumerate(row["tasks"]):
                out[i][k] = row[key][col]
        return out

    def format(self) -> str:
        """The matrix so far: normalised scores (returns where a score is undefined)."""
        scores, returns = self.matrix("scores"), self.matrix("returns")
        head = "after \\ on " + "".join(f"{'task ' + str(j):>10s}" for j in range(self.num_tasks))
        lines = [head]
        for i in range(self.num_tasks):
            if i not in self.rows:
                continue
            cells = []
            for j in range(self.num_tasks):
                s, r = scores[i][j], returns[i][j]
                cells.append(f"{s:10.3f}" if s is not None else (f"{r:9.1f}r" if r is not None else f"{'-':>10s}"))
            lines.append(f"{'task ' + str(i):>11s}" + "".join(cells))
        lines.append("(normalised score: 0 = uniform-random policy, 1 = the behavior agent; 'r' = raw return)")
        return "\n".join(lines)

    def document(self, specs: Sequence[Mapping[str, Any]], datasets: Sequence[Mapping[str, Any]],
                 config: Mapping[str, Any], episodes: int, seed: int, history: Sequence[Mapping[str, Any]] = (),
                 checkpoints: Sequence[str] = (), extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
        from cugro_ros.core.evaluation.report import method_result, results_document

        entry = method_result(self.method, self.num_tasks, self.rows, history, checkpoints)
        entry["closed_loop"] = {str(i): {k: v for k, v in row.items()
                                         if k not in ("tasks", "returns", "scores", "episode_returns", "seconds")}
                                for i, row in sorted(self.rows.items())}
        return results_document({self.method: entry}, specs, datasets, config, episodes, seed, extra)


