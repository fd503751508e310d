"""Recover a dataset file whose writer was killed before finishing it (`kill -9`, power loss).

Such a file has no summary, no footer, and usually a last chunk that was only partly written.
The recovery reads it record by record from the start (mcap's stream reader), keeps every
chunk that is complete and passes its CRC, stops at the first damaged or cut record, and
writes a finished file with the same channels, QoS/type-hash metadata and metadata records.

What is lost is bounded by what the writer held in memory: the open chunk, i.e. at most
`chunk_transitions` transitions (the recorder also closes a chunk every `flush_period_s`).

The records of the copy describe what it holds: its `cugro_dataset` record is written anew from
the transitions kept (the source's one, which a finished file writes before its last chunk, is
never copied). A dataset file of which no complete transition survives (its first chunk, which
also defines the channels, is cut; or it ends after its header or `cugro_task` record) is not
recovered: `recover_file` raises `DatasetError` naming the file and writes nothing.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from cugro_ros.core.data import msg_defs
from cugro_ros.core.data.cdr import CdrError, decode_string
from cugro_ros.core.data.dataset import DatasetError
from cugro_ros.core.data.dataset_format import (
    DATASET_METADATA,
    DEFAULT_CHUNK_TRANSITIONS,
    RECOVERY_METADATA,
    TASK_METADATA,
    DatasetWriter,
    parse_qos_yaml,
)
from cugro_ros.core.data.mcap_writer import MAGIC, McapWriter
from cugro_ros.core.tasks import TaskSpec, TaskSpecError

_STOP_ERRORS = (McapError, EOFError, struct.error, ValueError, UnicodeDecodeError, MemoryError)


@dataclass
class RecoveryReport:
    source: str
    output: str
    was_finished: bool
    chunks: int                      # complete chunks kept
    transitions: int
    messages: int                    # all messages kept (task messages included)
    bytes_read: int                  # bytes of the source up to the end of the last good record
    bytes_total: int
    stopped_because: str             # "" when the source was read to its footer
    details: dict[str, Any] = field(default_factory=dict)


def _scan(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], list[Metadata], list[Message], dict[str, Any]]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: list[Metadata] = []
    messages: list[Message] = []
    state = {"chunks": 0, "good_offset": 0, "finished": False, "stopped": "", "compression": None}
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise DatasetError(f"{path} is not an MCAP file: nothing to recover")
        f.seek(0)
        reader = StreamReader(f, skip_magic=False, emit_chunks=True, record_size_limit=1 << 32)
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except _STOP_ERRORS as exc:
                at, size = state["good_offset"], os.fstat(f.fileno()).st_size
                if isinstance(exc, (EOFError, EndOfFile)) and at == size:
                    state["stopped"] = f"the file ends after byte {at} without a footer"
                elif isinstance(exc, (EOFError, EndOfFile)):
                    state["stopped"] = f"the file is cut inside a record after byte {at} ({size - at} bytes lost)"
                else:
                    state["stopped"] = f"unreadable record after byte {at}: {type(exc).__name__} {exc}"
                break
            try:
                inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            except _STOP_ERRORS as exc:
                state["stopped"] = f"chunk after byte {state['good_offset']} is damaged: {exc}"
                break
            except Exception as exc:  # zstd/lz4 decompression errors have their own types
                state["stopped"] = f"chunk after byte {state['good_offset']} does not decompress: {exc}"
                break
            if isinstance(record, Chunk):
                state["chunks"] += 1
                if state["compression"] is None:
                    state["compression"] = record.compression or "none"
            for r in inner:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message):
                    messages.append(r)
                elif isinstance(r, Metadata):
                    metadata.append(r)
                elif isinstance(r, Footer):
                    state["finished"] = True
            state["good_offset"] = f.tell()
    return schemas, channels, metadata, messages, state


def _channel_of(channels: dict[int, Channel], schemas: dict[int, Schema], type_name: str, topic: str | None,
                base: str) -> Channel | None:
    for c in channels.values():
        schema = schemas.get(c.schema_id)
        if schema is None or schema.name != type_name:
            continue
        if (topic and c.topic == topic) or (not topic and c.topic.rsplit("/", 1)[-1] == base):
            return c
    return None


def recover_file(source: str | os.PathLike, output: str | os.PathLike | None = None, *,
                 overwrite: bool = False, chunk_transitions: int = DEFAULT_CHUNK_TRANSITIONS) -> RecoveryReport:
    """Write a finished copy of `source` with every complete chunk; returns what was kept.

    `output` defaults to `<name>.recovered.mcap` next to the source; it may be the source itself
    (in-place: written to a temporary file first, then renamed over it).
    """
    source = Path(source)
    output = Path(output) if output else source.with_name(source.stem + ".recovered.mcap")
    if output.exists() and not overwrite and output.resolve() != source.resolve():
        raise FileExistsError(f"{output} exists; pass overwrite=True (--force) to replace it")
    schemas, channels, metadata, messages, state = _scan(source)
    meta: dict[str, dict[str, str]] = {}
    for m in metadata:
        meta.setdefault(m.name, {}).update(m.metadata)
    tmp = output.with_name(f".{output.name}.partial")
    if tmp.exists():
        tmp.unlink()
    task_meta = meta.get(TASK_METADATA, {})
    task_ch = _channel_of(channels, schemas, msg_defs.STRING, task_meta.get("task_topic"), "task")
    tr_ch = _channel_of(channels, schemas, msg_defs.FLOAT64_MULTI_ARRAY, task_meta.get("transition_topic"),
                        "transition")
    spec = None
    if task_ch is not None and tr_ch is not None:
        try:
            if "task_spec" in task_meta:
                spec = TaskSpec.from_json(task_meta["task_spec"])
            else:
                first = next((m for m in messages if m.channel_id == task_ch.id), None)
                spec = TaskSpec.from_json(decode_string(first.data)) if first else None
        except (TaskSpecError, CdrError):
            spec = None
    if spec is None and (TASK_METADATA in meta or DATASET_METADATA in meta):
        # A dataset file whose channels or task spec did not survive: a copy would hold no transition
        # under records that describe the ones lost.
        if (task_ch is None or tr_ch is None) and state["finished"]:
            why = "it has no task and transition channels"
        elif task_ch is None or tr_ch is None:
            why = "no complete transition (the first chunk, which defines the task and transition channels, is lost)"
        else:
            why = "its task spec is missing or invalid"
        raise DatasetError(_nothing_to_recover(source, why, state))
    if spec is None and not state["finished"] and not messages:
        raise DatasetError(_nothing_to_recover(source, "no complete chunk holds a message", state))
    try:
        if spec is not None:
            counts = _write_dataset_copy(tmp, spec, task_ch, tr_ch, messages, meta, state, source, chunk_transitions)
        else:
            counts = _write_generic_copy(tmp, schemas, channels, metadata, messages, state, source,
                                         chunk_transitions)
        os.replace(tmp, output)
    finally:
        if tmp.exists():
            tmp.unlink()
    return RecoveryReport(
        source=str(source), output=str(output), was_finished=state["finished"], chunks=state["chunks"],
        transitions=counts["transitions"], messages=counts["messages"], bytes_read=state["good_offset"],
        bytes_total=source.stat().st_size if source.exists() else 0, stopped_because=state["stopped"],
        details={"dataset": spec is not None, "rejected": counts.get("rejected", 0)},
    )


def _nothing_to_recover(source: Path, why: str, state: dict[str, Any]) -> str:
    """The one-line reason a recovery is refused (nothing is written)."""
    stopped = " ".join(str(state["stopped"]).split())
    return f"{source}: nothing to recover, no file written: {why}" + (f"; {stopped}" if stopped else "")


def _recovery_record(source: Path, state: dict[str, Any]) -> dict[str, str]:
    recovery = {"recovered_from": str(source), "source_was_finished": state["finished"],
                "chunks_recovered": state["chunks"], "bytes_recovered": state["good_offset"],
                "stopped_because": state["stopped"]}
    return {k: str(v) for k, v in recovery.items()}


def _qos_and_extra(channel: Channel) -> tuple[list[dict[str, Any]] | None, str | None, dict[str, str]]:
    md = dict(channel.metadata)
    try:
        qos = parse_qos_yaml(md.pop("offered_qos_profiles", ""))
    except ValueError:
        qos = []
    return qos or None, md.pop("topic_type_hash", None), md


def _write_dataset_copy(tmp: Path, spec: TaskSpec, task_ch: Channel, tr_ch: Channel, messages: list[Message],
                        meta: dict[str, dict[str, str]], state: dict[str, Any], source: Path,
                        chunk_transitions: int) -> dict[str, int]:
    task_qos, task_hash, task_extra = _qos_and_extra(task_ch)
    tr_qos, tr_hash, tr_extra = _qos_and_extra(tr_ch)
    hashes = {k: v for k, v in ((msg_defs.STRING, task_hash), (msg_defs.FLOAT64_MULTI_ARRAY, tr_hash)) if v}
    task_meta = dict(meta.get(TASK_METADATA, {}))
    source_kind = task_meta.pop("source", "recorder")
    for key in ("created_unix_ns", "writer", "format", "format_version"):
        task_meta.pop(key, None)
    writer = DatasetWriter(tmp, spec, task_topic=task_ch.topic, transition_topic=tr_ch.topic,
                           compression=state["compression"] or "zstd", chunk_transitions=chunk_transitions,
                           task_qos=task_qos, transition_qos=tr_qos, type_hashes=hashes,
                           channel_metadata={task_ch.topic: task_extra, tr_ch.topic: tr_extra},
                           source=source_kind, task_metadata=task_meta, overwrite=True)
    try:
        batch: list[Message] = []

        def flush() -> None:
            if batch:
                writer.write_raw([m.data for m in batch], [m.log_time for m in batch], [m.publish_time for m in batch])
                batch.clear()

        for m in messages:
            if m.channel_id == tr_ch.id:
                batch.append(m)
                if len(batch) >= 10_000:
                    flush()
            elif m.channel_id == task_ch.id:
                flush()
                writer.write_task(m.data, m.log_time)
        flush()
        if writer.count == 0:
            why = "it holds no transitions" if state["finished"] else \
                "no complete transition (no complete chunk holds one)"
            if writer.rejected:
                why += f" ({writer.rejected} malformed ones rejected: {writer.last_error})"
            raise DatasetError(_nothing_to_recover(source, why, state))
        # Only the returns come from the source's cugro_dataset record (a finished file writes it before
        # its last chunk, so it may count transitions that are lost); the counts, seq range and episodes
        # of the new record are those of the transitions kept.
        old = meta.get(DATASET_METADATA, {})
        returns = {}
        for key in ("behavior_return", "random_return"):
            try:
                returns[key] = float(old[key])
            except (KeyError, ValueError):
                pass
        writer.set_returns(returns.get("behavior_return"), returns.get("random_return"))
        writer.mcap.add_metadata(RECOVERY_METADATA, _recovery_record(source, state))
        info = writer.finish({"recovered": True})
    except BaseException:
        writer.abandon()
        raise
    return {"transitions": info["transitions"], "messages": info["transitions"] + info["task_messages"],
            "rejected": info["rejected"]}


def _write_generic_copy(tmp: Path, schemas: dict[int, Schema], channels: dict[int, Channel],
                        metadata: list[Metadata], messages: list[Message], state: dict[str, Any], source: Path,
                        chunk_transitions: int) -> dict[str, int]:
    """Any other MCAP file: the same schemas, channels, metadata and messages, plus a `cugro_recovery` record."""
    w = McapWriter(tmp, compression=state["compression"] or "zstd", chunk_messages=chunk_transitions, overwrite=True)
    try:
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in schemas.items()}
        channel_ids = {}
        for cid, c in channels.items():
            if c.schema_id == 0 or c.schema_id in schema_ids:
                channel_ids[cid] = w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0),
                                                      c.metadata)
        for m in metadata:
            if m.name != RECOVERY_METADATA:
                w.add_metadata(m.name, m.metadata)
        w.add_metadata(RECOVERY_METADATA, _recovery_record(source, state))
        kept = 0
        for m in messages:
            if m.channel_id in channel_ids:
                w.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
                kept += 1
        w.finish()
    except BaseException:
        w.abandon()
        raise
    return {"transitions": 0, "messages": kept}
