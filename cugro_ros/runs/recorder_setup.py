"""The recorder node's parameters and what it reads and announces, ROS-free: `RecorderParams` (declared by
ros/nodes/recorder.py through ros/parameters.py; its table in docs/interfaces.md is generated from it),
`check_params`, the one judgement of the start-up values and of every set request (a refusal names the
parameter), the `RecordingConfig` they give, the collector's end-of-task report as the recorder reads it,
and the announcement of a finished file. The file logic and the writer thread are core/data/recording.py.
"""

from __future__ import annotations

import dataclasses
import json
import os
import tempfile
from typing import Any

from cugro_ros.core.data.dataset_format import dataset_file_name
from cugro_ros.core.data.mcap_writer import COMPRESSIONS
from cugro_ros.core.data.recording import RecordingConfig
from cugro_ros.core.finite import finite_or_none
from cugro_ros.core.parameter_spec import param
from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.tasks import TaskSpec, reference_tasks
from cugro_ros.runs.topology import DATASET_TOPIC, TASK_TOPIC, TRANSITION_TOPIC

TOPIC_PARAMS = ("task_topic", "transition_topic", "returns_topic", "dataset_topic")
_NOT_EMPTY = "not empty"


@dataclasses.dataclass(frozen=True)
class RecorderParams:
    output_dir: str = param("datasets", "directory for the dataset files; created if missing",
                            constraint="a writable directory")
    file_pattern: str = param("task{index:03d}_{family}_{stamp}.mcap", "file name per task; fields {index} {family} "
                              "{env_id} {stamp} (YYYYmmdd-HHMMSS); an existing name gets a _N suffix",
                              constraint="gives a plain file name (no '/')")
    compression: str = param("zstd", "chunk compression: " + " | ".join(COMPRESSIONS), choices=COMPRESSIONS)
    chunk_transitions: int = param(1000, "messages per MCAP chunk: the most a killed recorder loses",
                                   bounds=(1, 10**7))
    flush_period_s: float = param(1.0, "the open chunk is written at least this often (bounds loss in time)",
                                  bounds=(0.01, 3600.0))
    drain_timeout_s: float = param(2.0, "after a task switch, how long the old file waits for its late transitions",
                                   bounds=(0.0, 3600.0))
    queue_depth: int = param(10000, "KEEP_LAST depth of the RELIABLE transition subscription", bounds=(1, 10**6),
                             read_only=True)
    max_pending: int = param(100000, "transitions kept while no task message has arrived yet (oldest dropped "
                             "beyond)", bounds=(0, 10**8), read_only=True)
    task_topic: str = param(TASK_TOPIC, "task spec topic (std_msgs/String JSON, latched)", read_only=True,
                            constraint=_NOT_EMPTY)
    transition_topic: str = param(TRANSITION_TOPIC, "transition topic (labelled std_msgs/Float64MultiArray)",
                                  read_only=True, constraint=_NOT_EMPTY)
    returns_topic: str = param("collector/done", "JSON report with task, behavior_return, random_return (the "
                               "collector's ~/done)", read_only=True, constraint=_NOT_EMPTY)
    finish_on_report: bool = param(True, "a report on returns_topic ends its task: the task's file is finished and "
                                   "announced once it holds the report's `transitions` (or after drain_timeout_s), "
                                   "so the last task of a sequence is announced without stopping the recorder")
    dataset_topic: str = param(DATASET_TOPIC, "latched announcement of each finished dataset file (JSON)",
                               read_only=True, constraint=_NOT_EMPTY)
    diagnostics_period_s: float = param(1.0, "seconds between /diagnostics reports", bounds=(0.01, 3600.0),
                                        read_only=True)


def check_output_dir(path: str) -> None:
    """Create the directory if needed and prove it writable; raises ConfigError."""
    if not path:
        raise ConfigError("output_dir must not be empty")
    try:
        os.makedirs(path, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".recorder-write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ConfigError(f"output_dir '{path}' is not a writable directory: {exc.strerror or exc}") from None


def check_params(p: RecorderParams, changed: frozenset[str] = frozenset()) -> None:
    """The rules the descriptors cannot express (range, type and choices they do); ConfigError naming the
    parameter. The output directory is created here, so that a refusal comes before any file would be."""
    try:
        dataset_file_name(reference_tasks("halfcheetah_vel", 1)[0], p.file_pattern, stamp="20250101-000000")
    except ValueError as exc:
        raise ConfigError(f"file_pattern: {exc}") from None
    for name in TOPIC_PARAMS:
        if not getattr(p, name):
            raise ConfigError(f"{name} must not be empty")
    check_output_dir(p.output_dir)


def recording_config(p: RecorderParams, task_topic: str, transition_topic: str,
                     channel_metadata: dict[str, dict[str, str]]) -> RecordingConfig:
    """What the file logic is told: `task_topic` and `transition_topic` as the node resolved them,
    `channel_metadata` the extra keys per topic (the node's own subscription QoS)."""
    # Absolute, so that the announced paths mean the same file to every reader, whatever its working
    # directory or roots (a relative announcement was resolved against the learner's first root).
    return RecordingConfig(output_dir=os.path.abspath(os.path.expanduser(p.output_dir)), file_pattern=p.file_pattern,
                           compression=p.compression, chunk_transitions=p.chunk_transitions,
                           flush_period_s=p.flush_period_s, drain_timeout_s=p.drain_timeout_s,
                           max_pending=p.max_pending, task_topic=task_topic, transition_topic=transition_topic,
                           channel_metadata=channel_metadata)


@dataclasses.dataclass(frozen=True)
class ReturnsReport:
    """What the recorder takes from the collector's end-of-task report."""

    spec: TaskSpec
    behavior_return: float | None
    random_return: float | None
    transitions: int | None      # the task's transition count, when the report gives a whole number >= 0


def returns_report(text: str) -> ReturnsReport:
    """The collector's JSON report (`task` or `task_spec`, `behavior_return`, `random_return`, `transitions`);
    ValueError when it is not JSON or names no valid task. A non-finite return is None."""
    report = json.loads(text)
    if not isinstance(report, dict):
        raise ValueError(f"a report is a JSON object, got {type(report).__name__}")
    spec = TaskSpec.from_dict(report.get("task", report.get("task_spec")))
    count = report.get("transitions")
    count = count if isinstance(count, int) and not isinstance(count, bool) and count >= 0 else None
    return ReturnsReport(spec, finite_or_none(report.get("behavior_return")),
                         finite_or_none(report.get("random_return")), count)


def announcement(info: dict[str, Any], finished: list[dict[str, Any]]) -> dict[str, Any]:
    """The `dataset` topic's JSON for a finished file (docs/datasets.md; NaN returns -> null): `info` is
    `Recording`'s for the file, `finished` every file's finished so far, this one's included."""
    return {"path": info["path"], "task_spec": info["task_spec"], "transitions": info["transitions"],
            "behavior_return": finite_or_none(info["behavior_return"]),
            "random_return": finite_or_none(info["random_return"]),
            "seq_gaps": info["seq_gaps"], "rejected": info["rejected"],
            "finished_unix_ns": info["finished_unix_ns"], "datasets": [f["path"] for f in finished]}
