"""Read dataset files into a `Dataset`: validated, vectorised, never a silent partial array.

`read_dataset(paths)` reads one or more files of the same task (concatenated in the order
given). Each file must be a finished MCAP with the task and transition channels of the
expected types; every transition must have the file's layout, and the count must equal the
file's statistics. Any problem raises `DatasetError` naming the file.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel

from cugro_ros.core.data import msg_defs
from cugro_ros.core.data.cdr import CdrError, TransitionCdr, decode_string, decode_transitions, parse_transition_header
from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.data.dataset_format import (
    DATASET_METADATA,
    DEFAULT_TASK_TOPIC,
    DEFAULT_TRANSITION_TOPIC,
    RECOVERY_METADATA,
    TASK_METADATA,
    parse_qos_yaml,
)
from cugro_ros.core.data.mcap_reader import McapFile, McapFormatError
from cugro_ros.core.finite import FLOAT32_MAX
from cugro_ros.core.tasks import TaskSpec, TaskSpecError
from cugro_ros.core.transition import VALUE_RULES

PathLike = str | os.PathLike


@dataclass
class _FileData:
    path: Path
    spec: TaskSpec
    cdr: TransitionCdr
    data: np.ndarray                      # (N, width) float64, the transition vectors
    log_times: np.ndarray                 # (N,) uint64 ns
    task_meta: dict[str, str] = field(default_factory=dict)
    dataset_meta: dict[str, Any] = field(default_factory=dict)


def find_channel(f: McapFile, type_name: str, topic: str | None, default_topic: str) -> Channel:
    """The channel of `topic` (from the file's metadata) or, without metadata, the one whose last
    name component matches `default_topic` (so namespaced recordings read too)."""
    base = default_topic.rsplit("/", 1)[-1]
    if topic:
        found = [c for c in f.channels.values() if c.topic == topic]
    else:
        found = [c for c in f.channels.values() if c.topic.rsplit("/", 1)[-1] == base]
    topics = sorted(c.topic for c in f.channels.values())
    if not found:
        raise DatasetError(f"{f.path} lacks the expected channel '{topic or default_topic}' ({type_name}); "
                           f"its channels are {topics}")
    if len(found) > 1:
        raise DatasetError(f"{f.path} has several '{base}' channels {[c.topic for c in found]}; expected one")
    channel = found[0]
    schema = f.schemas.get(channel.schema_id)
    if schema is None or schema.name != type_name:
        got = schema.name if schema else f"missing schema id {channel.schema_id}"
        raise DatasetError(f"{f.path}: schema mismatch on channel '{channel.topic}': {got}, expected {type_name}")
    if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
        raise DatasetError(f"{f.path}: channel '{channel.topic}' has schema encoding '{schema.encoding}' and message "
                           f"encoding '{channel.message_encoding}'; expected 'ros2msg' and 'cdr'")
    return channel


def _json_field(meta: dict[str, str], key: str, default: Any = None) -> Any:
    if key not in meta:
        return default
    try:
        return json.loads(meta[key])
    except json.JSONDecodeError:
        return meta[key]


def _spec_of(f: McapFile, task_channel: Channel, task_meta: dict[str, str]) -> TaskSpec:
    specs = []
    try:
        if "task_spec" in task_meta:
            specs.append(("metadata record cugro_task", TaskSpec.from_json(task_meta["task_spec"])))
        for i, (_, payload) in enumerate(f.read_messages(task_channel.id)):
            specs.append((f"task message {i}", TaskSpec.from_json(decode_string(payload))))
    except (TaskSpecError, CdrError) as exc:
        raise DatasetError(f"{f.path}: the task spec is invalid: {exc}") from exc
    except McapFormatError as exc:
        raise DatasetError(str(exc)) from exc
    if not specs:
        raise DatasetError(f"{f.path} holds no task spec (no cugro_task metadata, no message on "
                           f"'{task_channel.topic}')")
    first_where, first = specs[0]
    for where, spec in specs[1:]:
        if spec != first:
            raise DatasetError(f"{f.path} mixes tasks: {where} is {spec.describe()}, {first_where} is "
                               f"{first.describe()}; a dataset file holds one task")
    return first


def _read_file(path: PathLike, validate_crcs: bool) -> _FileData:
    path = Path(path)
    try:
        with McapFile(path, validate_crcs=validate_crcs) as f:
            if f.header.profile != "ros2":
                raise DatasetError(f"{path} has MCAP profile '{f.header.profile}', expected 'ros2'")
            meta = f.metadata_dict()
            task_meta = meta.get(TASK_METADATA, {})
            dataset_meta = {k: _json_field(meta[DATASET_METADATA], k) for k in meta.get(DATASET_METADATA, {})}
            tr = find_channel(f, msg_defs.FLOAT64_MULTI_ARRAY, task_meta.get("transition_topic"),
                               DEFAULT_TRANSITION_TOPIC)
            task = find_channel(f, msg_defs.STRING, task_meta.get("task_topic"), DEFAULT_TASK_TOPIC)
            spec = _spec_of(f, task, task_meta)
            count = f.channel_count(tr.id)
            if count is None:
                raise DatasetError(f"{path} has no statistics record: cannot check that no transition is missing")
            if count == 0:
                raise DatasetError(f"{path} holds no transitions on '{tr.topic}'")
            cdr, data, times, at = None, None, np.empty(count, dtype=np.uint64), 0
            for block_times, rows in f.iter_channel_blocks(tr.id):
                if cdr is None:
                    try:
                        cdr = parse_transition_header(rows[0].tobytes(), f"{path}: transition 0")
                    except CdrError as exc:
                        raise DatasetError(str(exc)) from exc
                    data = np.empty((count, cdr.layout.width), dtype=np.float64)
                n = len(rows)
                if at + n > count:
                    raise DatasetError(f"{path} holds more transitions than its statistics say ({count})")
                if rows.shape[1] != cdr.size:
                    raise DatasetError(f"{path}: transition {at} is {rows.shape[1]} bytes, transition 0 is "
                                       f"{cdr.size}: the layout changed inside one task's file")
                try:
                    data[at:at + n] = decode_transitions(cdr, rows)
                except CdrError as exc:
                    raise DatasetError(f"{path}: from transition {at}: {exc}") from exc
                times[at:at + n] = block_times
                at += n
    except McapFormatError as exc:
        raise DatasetError(str(exc)) from exc
    if at != count:
        raise DatasetError(f"{path} holds {at} transitions, its statistics say {count}: the file is damaged")
    expected = dataset_meta.get("transitions")
    if isinstance(expected, int) and expected != count:
        raise DatasetError(f"{path} holds {count} transitions, its cugro_dataset record says {expected}")
    for key, got in (("obs_dim", cdr.layout.obs_dim), ("act_dim", cdr.layout.act_dim)):
        want = dataset_meta.get(key)
        if isinstance(want, int) and want != got:
            raise DatasetError(f"{path}: dimension mismatch: transitions have {key}={got}, "
                               f"the cugro_dataset record says {want}")
    return _FileData(path, spec, cdr, data, times, task_meta, dataset_meta)


def _check_values(fd: _FileData) -> dict[str, np.ndarray]:
    """The rule every writer applies (`TransitionLayout.value_problems`): a file that breaks it names the row."""
    problems = fd.cdr.layout.value_problems(fd.data)
    fields = fd.cdr.layout.unpack(fd.data)
    if problems:
        name, reason, mask = problems[0]
        k = int(np.flatnonzero(mask)[0])
        row = np.atleast_1d(fields[name][k])
        shown = row[0] if row.size == 1 else row[~np.isfinite(row) | (np.abs(row) > FLOAT32_MAX)][0]
        raise DatasetError(f"{fd.path}: transition {k} has {name}={float(shown)!r}: {VALUE_RULES[reason]}")
    return fields


def _float(value: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def read_dataset(paths: PathLike | Iterable[PathLike], *, validate_crcs: bool = True) -> Dataset:
    """One task's `Dataset` from one or more dataset files (concatenated in the given order).

    Raises DatasetError naming the file when a file is not a finished MCAP (an unrecovered one
    says to run `cugro dataset recover`), lacks a channel, has a schema, layout or dimension
    mismatch, is truncated or damaged, or when the files hold different tasks.
    """
    paths = [paths] if isinstance(paths, (str, os.PathLike)) else list(paths)
    if not paths:
        raise DatasetError("read_dataset: no dataset files given")
    files = [_read_file(p, validate_crcs) for p in paths]
    first = files[0]
    for fd in files[1:]:
        if fd.spec != first.spec:
            raise DatasetError(f"{fd.path} holds task {fd.spec.describe()}, {first.path} holds "
                               f"{first.spec.describe()}: read_dataset reads one task's files")
        if fd.cdr.layout != first.cdr.layout:
            raise DatasetError(f"{fd.path}: dimension mismatch: obs/act dims {fd.cdr.layout.obs_dim}/"
                               f"{fd.cdr.layout.act_dim}, {first.path} has {first.cdr.layout.obs_dim}/"
                               f"{first.cdr.layout.act_dim}")
    parts = [_check_values(fd) for fd in files]

    def cat(name: str) -> np.ndarray:
        return np.concatenate([p[name] for p in parts]) if len(parts) > 1 else np.ascontiguousarray(parts[0][name])

    returns = {}
    for key in ("behavior_return", "random_return"):
        values = [_float(fd.dataset_meta.get(key)) for fd in files]
        known = [v for v in values if not math.isnan(v)]
        returns[key] = known[0] if known else float("nan")
    per_file = []
    for fd, p in zip(files, parts, strict=True):
        seq = p["seq"]
        steps = np.diff(seq)
        per_file.append({
            "path": str(fd.path), "transitions": len(fd.data), "seq_range": [int(seq[0]), int(seq[-1])],
            "seq_gaps": int(np.sum(steps[steps > 1] - 1)), "seq_resets": int(np.sum(steps < 1)),
            "log_time_ns": [int(fd.log_times[0]), int(fd.log_times[-1])],
            "writer": fd.task_meta.get("writer", ""), "source": fd.task_meta.get("source", ""),
            "recovered": RECOVERY_METADATA in fd.dataset_meta or bool(fd.dataset_meta.get("recovered")),
            "behavior_return": _float(fd.dataset_meta.get("behavior_return")),
            "random_return": _float(fd.dataset_meta.get("random_return")),
        })
    return Dataset(
        spec=first.spec, obs=cat("obs"), actions=cat("action"), rewards=cat("reward"), next_obs=cat("next_obs"),
        terminated=cat("terminated").astype(bool), truncated=cat("truncated").astype(bool),
        episode=cat("episode").astype(np.int64), step=cat("step").astype(np.int64),
        behavior_return=returns["behavior_return"], random_return=returns["random_return"],
        metadata={"files": [str(fd.path) for fd in files], "per_file": per_file,
                  "transition_layout": [list(d) for d in first.cdr.layout.dims()],
                  "first_seq": [int(p["seq"][0]) for p in parts]},
    )


def dataset_info(path: PathLike) -> dict[str, Any]:
    """What a file holds, from its summary and metadata (no transition is decoded)."""
    path = Path(path)
    try:
        with McapFile(path, validate_crcs=False) as f:
            stats = f.statistics
            channels = []
            for c in sorted(f.channels.values(), key=lambda c: c.id):
                schema = f.schemas.get(c.schema_id)
                try:
                    qos = parse_qos_yaml(c.metadata.get("offered_qos_profiles", ""))
                except ValueError:
                    qos = []
                channels.append({"topic": c.topic, "type": schema.name if schema else "?",
                                 "messages": f.channel_count(c.id), "type_hash": c.metadata.get("topic_type_hash", ""),
                                 "qos": qos})
            meta = f.metadata_dict()
            info = {
                "path": str(path), "finished": True, "bytes": f.size, "profile": f.header.profile,
                "library": f.header.library, "channels": channels, "chunks": len(f.chunk_indexes),
                "compression": sorted({c.compression or "none" for c in f.chunk_indexes}),
                "messages": stats.message_count if stats else None,
                "duration_s": (stats.message_end_time - stats.message_start_time) / 1e9 if stats else None,
                "metadata": {name: {k: _json_field(m, k) for k in m} for name, m in meta.items()},
            }
    except McapFormatError as exc:
        raise DatasetError(str(exc)) from exc
    transitions = [c for c in info["channels"] if c["type"] == msg_defs.FLOAT64_MULTI_ARRAY]
    if transitions and transitions[0]["messages"]:
        info["transitions"] = transitions[0]["messages"]
        info["bytes_per_transition"] = f.size / transitions[0]["messages"]
    return info
