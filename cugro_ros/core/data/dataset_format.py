"""The dataset file: one finished MCAP file per task, as the recorder writes it.

Layout of a file (see docs/datasets.md):
- MCAP profile `ros2`; two channels, `cdr` encoded, schemas `ros2msg` with the full definition:
  the task topic (std_msgs/String, the TaskSpec JSON, recorded first) and the transition topic
  (std_msgs/Float64MultiArray with the labelled layout of core/transition.py);
  each channel's metadata holds `offered_qos_profiles` (rosbag2's YAML) and `topic_type_hash`.
- Metadata record `cugro_task` (written when the file opens): format, writer, task spec, env id.
- Metadata record `cugro_dataset` (written when it is finished): transition count, dims, layout,
  field names, sequence range and gaps, episodes, behavior/random returns, and the writer's
  statistics (received / rejected messages).
- zstd (or lz4) chunks of `chunk_transitions` messages, each followed by its message indexes.

`DatasetWriter` is shared by the recorder node (raw CDR bytes as received) and `write_dataset`
(arrays from an in-process run), so both produce the same format.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from cugro_ros.core.data import cdr as cdr_mod
from cugro_ros.core.data import msg_defs
from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.data.mcap_writer import McapWriter
from cugro_ros.core.tasks import TaskSpec
from cugro_ros.core.transition import FIELD_ORDER, VALUE_RULES, TransitionLayout
from cugro_ros.core.version import __version__

FORMAT_NAME = "cugro_ros.dataset"
FORMAT_VERSION = "1"
WRITER = f"cugro_ros {__version__}"
TASK_METADATA = "cugro_task"
DATASET_METADATA = "cugro_dataset"
RECOVERY_METADATA = "cugro_recovery"
DEFAULT_TASK_TOPIC = "/task"
DEFAULT_TRANSITION_TOPIC = "/transition"
DEFAULT_CHUNK_TRANSITIONS = 1000

# QoS profiles as plain dicts (the core has no rclpy); the nodes' profiles in ros/common.py.
_INFINITE = {"sec": 9223372036, "nsec": 854775807}   # RMW_DURATION_INFINITE as rosbag2 writes it
TASK_QOS = {"history": "keep_last", "depth": 1, "reliability": "reliable", "durability": "transient_local"}
STREAM_QOS = {"history": "keep_last", "depth": 10000, "reliability": "reliable", "durability": "volatile"}


def qos_yaml(profiles: list[dict[str, Any]]) -> str:
    """rosbag2's `offered_qos_profiles` YAML (a list of profiles, policy names as strings)."""
    lines = []
    for p in profiles:
        lines += [f"- history: {p.get('history', 'keep_last')}", f"  depth: {int(p.get('depth', 0))}",
                  f"  reliability: {p.get('reliability', 'reliable')}",
                  f"  durability: {p.get('durability', 'volatile')}"]
        for key in ("deadline", "lifespan"):
            d = p.get(key, _INFINITE)
            lines += [f"  {key}:", f"    sec: {int(d['sec'])}", f"    nsec: {int(d['nsec'])}"]
        lines.append(f"  liveliness: {p.get('liveliness', 'automatic')}")
        d = p.get("liveliness_lease_duration", _INFINITE)
        lines += ["  liveliness_lease_duration:", f"    sec: {int(d['sec'])}", f"    nsec: {int(d['nsec'])}"]
        avoid = str(bool(p.get("avoid_ros_namespace_conventions"))).lower()
        lines.append(f"  avoid_ros_namespace_conventions: {avoid}")
    return "\n".join(lines) + "\n" if lines else ""


def parse_qos_yaml(text: str) -> list[dict[str, Any]]:
    """The profiles of an `offered_qos_profiles` string (rosbag2 writes enums as strings or ints)."""
    import yaml

    profiles = yaml.safe_load(text) if text.strip() else []
    if not isinstance(profiles, list) or not all(isinstance(p, dict) for p in profiles):
        raise ValueError(f"offered_qos_profiles is not a YAML list of profiles: {text[:80]!r}")
    names = {"history": {0: "system_default", 1: "keep_last", 2: "keep_all"},
             "reliability": {0: "system_default", 1: "reliable", 2: "best_effort"},
             "durability": {0: "system_default", 1: "transient_local", 2: "volatile"},
             "liveliness": {0: "system_default", 1: "automatic", 3: "manual_by_topic"}}
    for p in profiles:
        for key, table in names.items():
            if isinstance(p.get(key), int):
                p[key] = table.get(p[key], "system_default")
    return profiles


def dataset_file_name(spec: TaskSpec, pattern: str = "task{index:03d}_{family}.mcap", **extra: Any) -> str:
    """File name from a pattern with fields index, family, env_id and any `extra` (e.g. stamp)."""
    try:
        name = pattern.format(index=spec.index, family=spec.family, env_id=spec.env_id, **extra)
    except (KeyError, IndexError, ValueError) as exc:
        raise ValueError(f"file name pattern {pattern!r} is invalid: {exc}") from exc
    if not name or "/" in name or name in (".", ".."):
        raise ValueError(f"file name pattern {pattern!r} gives {name!r}, not a plain file name")
    return name if name.endswith(".mcap") else name + ".mcap"


def _json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, allow_nan=True, default=str)


class DatasetWriter:
    """Write one task's dataset file.

    The task message goes first (`write_task`), then transitions: raw CDR messages as received
    (`write_raw`, used by the recorder: malformed ones are rejected and counted) or CDR rows
    built from arrays (`write_rows`). `finish()` writes the `cugro_dataset` record and the summary.
    """

    def __init__(self, path: str | os.PathLike, spec: TaskSpec, *, task_topic: str = DEFAULT_TASK_TOPIC,
                 transition_topic: str = DEFAULT_TRANSITION_TOPIC, compression: str = "zstd",
                 chunk_transitions: int = DEFAULT_CHUNK_TRANSITIONS,
                 task_qos: list[dict[str, Any]] | None = None, transition_qos: list[dict[str, Any]] | None = None,
                 type_hashes: dict[str, str] | None = None, channel_metadata: dict[str, dict[str, str]] | None = None,
                 source: str = "write_dataset", task_metadata: dict[str, str] | None = None,
                 overwrite: bool = False):
        self.path = Path(path)
        self.spec = spec
        self.task_topic, self.transition_topic = task_topic, transition_topic
        self.mcap = McapWriter(self.path, profile="ros2", library=WRITER, compression=compression,
                               chunk_messages=chunk_transitions, overwrite=overwrite)
        hashes = dict(msg_defs.TYPE_HASH, **(type_hashes or {}))
        extra = channel_metadata or {}
        ids = {}
        for topic, type_name, qos in ((task_topic, msg_defs.STRING, task_qos or [TASK_QOS]),
                                      (transition_topic, msg_defs.FLOAT64_MULTI_ARRAY, transition_qos or [STREAM_QOS])):
            schema = self.mcap.register_schema(type_name, "ros2msg", msg_defs.schema_text(type_name).encode())
            meta = {"offered_qos_profiles": qos_yaml(qos), "topic_type_hash": hashes[type_name],
                    **extra.get(topic, {})}
            ids[topic] = self.mcap.register_channel(topic, "cdr", schema, meta)
        self._task_channel, self._transition_channel = ids[task_topic], ids[transition_topic]
        self.created_ns = time.time_ns()
        self.mcap.add_metadata(TASK_METADATA, {
            "format": FORMAT_NAME, "format_version": FORMAT_VERSION, "writer": WRITER, "source": source,
            "task_spec": spec.to_json(), "family": spec.family, "task_index": str(spec.index),
            "env_id": spec.env_id, "horizon": str(spec.horizon), "task_topic": task_topic,
            "transition_topic": transition_topic, "created_unix_ns": str(self.created_ns),
            **(task_metadata or {}),
        })
        self.cdr: cdr_mod.TransitionCdr | None = None
        self._columns: tuple | None = None  # (cdr, seq column, episode column), cached per layout
        self.count = 0
        self.rejected = 0
        self.task_messages = 0
        self.first_seq: int | None = None
        self.last_seq: int | None = None
        self.seq_gaps = 0          # transitions missing between consecutive sequence numbers
        self.seq_resets = 0        # times the sequence number went backwards
        self.episodes: set[int] = set()
        self.behavior_return = float("nan")
        self.random_return = float("nan")
        self.last_error = ""

    # ---- messages ------------------------------------------------------------------------

    def write_task(self, data: bytes | None = None, log_time: int | None = None) -> None:
        """The task message (default: this writer's spec as a std_msgs/String)."""
        payload = cdr_mod.encode_string(self.spec.to_json()) if data is None else bytes(data)
        self.mcap.add_message(self._task_channel, time.time_ns() if log_time is None else log_time, payload,
                              sequence=self.task_messages)
        self.task_messages += 1

    def write_raw(self, payloads: list[bytes], log_times: list[int] | np.ndarray,
                  publish_times: list[int] | np.ndarray | None = None) -> int:
        """Serialized transitions as received; returns how many were rejected (wrong layout/size, bad values)."""
        if not payloads:
            return 0
        if self.cdr is None:
            for data in payloads:
                try:
                    self.cdr = cdr_mod.parse_transition_header(data)
                    break
                except cdr_mod.CdrError as exc:
                    self.last_error = str(exc)
            if self.cdr is None:
                self.rejected += len(payloads)
                return len(payloads)
        size = self.cdr.size
        log_times = np.asarray(log_times, dtype=np.uint64)
        publish_times = log_times if publish_times is None else np.asarray(publish_times, dtype=np.uint64)
        keep = np.fromiter(map(len, payloads), dtype=np.int64, count=len(payloads)) == size
        if not keep.all():
            self.last_error = f"transition of {len(payloads[int(np.flatnonzero(~keep)[0])])} bytes, " \
                              f"this task's transitions are {size}"
            payloads = [p for p, k in zip(payloads, keep, strict=True) if k]
        rows = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), size)
        rejected = int((~keep).sum())
        bad = cdr_mod.header_mismatch(self.cdr, rows)
        if len(bad):
            self.last_error = "transition with a different layout than the first one of this task"
            good = np.ones(len(rows), dtype=bool)
            good[bad] = False
            rows, rejected = rows[good], rejected + len(bad)
            keep[np.flatnonzero(keep)[bad]] = False
        if len(rows):
            # Values no reader may load (NaN, float32 overflow, counters that are not whole numbers, flags
            # other than 0/1): refused here, counted, so that a finished file always loads.
            problems = self.cdr.layout.value_problems(cdr_mod.decode_transitions(self.cdr, rows))
            if problems:
                name, reason, _ = problems[0]
                self.last_error = f"transition field '{name}' {VALUE_RULES[reason]}"
                bad = np.any([mask for _, _, mask in problems], axis=0)
                rows, rejected = rows[~bad], rejected + int(bad.sum())
                keep[np.flatnonzero(keep)[bad]] = False
        self.rejected += rejected
        self._write_checked(rows, log_times[keep], publish_times[keep])
        return rejected

    def write_rows(self, rows: np.ndarray, log_times: np.ndarray, publish_times: np.ndarray | None = None) -> None:
        """CDR rows (N, size) built with cdr.encode_transitions for this writer's layout."""
        if self.cdr is None:
            self.cdr = cdr_mod.parse_transition_header(rows[0].tobytes())
        if rows.shape[1] != self.cdr.size or len(cdr_mod.header_mismatch(self.cdr, rows)):
            raise DatasetError(f"{self.path}: transition rows do not match the layout of the first ones")
        self._write_checked(rows, np.asarray(log_times, dtype=np.uint64),
                            None if publish_times is None else np.asarray(publish_times, dtype=np.uint64))

    def _write_checked(self, rows: np.ndarray, log_times: np.ndarray, publish_times: np.ndarray | None) -> None:
        if len(rows) == 0:
            return
        if self._columns is None or self._columns[0] is not self.cdr:
            o = self.cdr.layout.offsets
            self._columns = (self.cdr, o["seq"], o["episode"])
        _, seq_col, episode_col = self._columns
        start = self.cdr.header_size
        values = np.ascontiguousarray(rows[:, start:start + 8 * (max(seq_col, episode_col) + 1)]).view("<f8")
        with np.errstate(invalid="ignore"):   # a seq beyond int64 is a hostile row (readers refuse it); no warning
            seq = values[:, seq_col].astype(np.int64)
        prev = np.concatenate([[self.last_seq if self.last_seq is not None else seq[0] - 1], seq[:-1]])
        step = seq - prev
        self.seq_gaps += int(np.sum(step[step > 1] - 1))
        self.seq_resets += int(np.sum(step < 1))
        if self.first_seq is None:
            self.first_seq = int(seq[0])
        self.last_seq = int(seq[-1])
        episodes = values[:, episode_col]
        lo, hi = episodes.min(), episodes.max()
        if lo == hi:  # the usual batch: one episode
            self.episodes.add(int(lo))
        else:
            self.episodes.update(np.unique(episodes).astype(np.int64).tolist())
        sequences = (self.count + np.arange(len(rows))).astype(np.uint32)
        self.mcap.add_messages(self._transition_channel, log_times, rows, publish_times, sequences)
        self.count += len(rows)

    def set_returns(self, behavior_return: float | None = None, random_return: float | None = None) -> None:
        if behavior_return is not None:
            self.behavior_return = float(behavior_return)
        if random_return is not None:
            self.random_return = float(random_return)

    def flush(self) -> None:
        """Close the open chunk now (bounds what a crash can lose in a slow stream)."""
        self.mcap.flush()

    # ---- finishing -----------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        layout = self.cdr.layout if self.cdr else None
        return {
            "format": FORMAT_NAME, "format_version": FORMAT_VERSION, "writer": WRITER,
            "transitions": self.count, "obs_dim": layout.obs_dim if layout else None,
            "act_dim": layout.act_dim if layout else None,
            "transition_layout": layout.dims() if layout else None, "field_names": list(FIELD_ORDER),
            "first_seq": self.first_seq, "last_seq": self.last_seq, "seq_gaps": self.seq_gaps,
            "seq_resets": self.seq_resets, "episodes": len(self.episodes),
            "behavior_return": self.behavior_return, "random_return": self.random_return,
            "rejected": self.rejected, "task_messages": self.task_messages,
        }

    def finish(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """Write the `cugro_dataset` metadata record and the summary; returns the summary dict."""
        info = dict(self.summary(), **(extra or {}))
        info["finished_unix_ns"] = time.time_ns()
        self.mcap.add_metadata(DATASET_METADATA, {k: v if isinstance(v, str) else _json(v) for k, v in info.items()})
        self.mcap.finish()
        info["path"] = str(self.path)
        return info

    def abandon(self) -> None:
        self.mcap.abandon()


def write_dataset(path: str | os.PathLike, dataset: Dataset, *, compression: str = "zstd",
                  chunk_transitions: int = DEFAULT_CHUNK_TRANSITIONS, start_time_ns: int | None = None,
                  period_ns: int = 1_000_000, overwrite: bool = False,
                  task_topic: str = DEFAULT_TASK_TOPIC, transition_topic: str = DEFAULT_TRANSITION_TOPIC) -> Path:
    """Write a finished dataset file from arrays, as the recorder would have recorded it.

    The transitions get sequence numbers 0..N-1 and log times `start_time_ns + i * period_ns`
    (default: now, 1 kHz) after the task message. Returns the path.
    """
    layout = TransitionLayout(dataset.obs_dim, dataset.act_dim)
    n = len(dataset)
    start = time.time_ns() if start_time_ns is None else int(start_time_ns)
    writer = DatasetWriter(path, dataset.spec, task_topic=task_topic, transition_topic=transition_topic,
                           compression=compression, chunk_transitions=chunk_transitions, overwrite=overwrite)
    try:
        writer.write_task(log_time=start)
        cdr = cdr_mod.transition_cdr(layout)
        writer.cdr = cdr
        o = layout.offsets
        block = max(chunk_transitions, 10_000)
        for at in range(0, n, block):
            sl = slice(at, min(n, at + block))
            m = sl.stop - sl.start
            data = np.empty((m, layout.width), dtype=np.float64)
            data[:, o["seq"]] = np.arange(sl.start, sl.stop)
            data[:, o["episode"]] = dataset.episode[sl]
            data[:, o["step"]] = dataset.step[sl]
            data[:, o["obs"]:o["obs"] + layout.obs_dim] = dataset.obs[sl]
            data[:, o["action"]:o["action"] + layout.act_dim] = dataset.actions[sl]
            data[:, o["reward"]] = dataset.rewards[sl]
            data[:, o["next_obs"]:o["next_obs"] + layout.obs_dim] = dataset.next_obs[sl]
            data[:, o["terminated"]] = dataset.terminated[sl]
            data[:, o["truncated"]] = dataset.truncated[sl]
            times = start + period_ns * (1 + np.arange(sl.start, sl.stop, dtype=np.uint64))
            writer.write_rows(cdr_mod.encode_transitions(cdr, data), times)
        writer.set_returns(dataset.behavior_return, dataset.random_return)
        extra = {"user_metadata": _json_safe(dataset.metadata)} if dataset.metadata else {}
        writer.finish(extra)
    except BaseException:
        writer.abandon()
        raise
    return writer.path


def _json_safe(value: Any) -> Any:
    """A JSON-serialisable copy of `value` (non-serialisable leaves become their str)."""
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return str(value)
