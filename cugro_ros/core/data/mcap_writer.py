"""A chunked MCAP writer that appends whole blocks of equal-size messages with numpy.

It writes what the MCAP specification and rosbag2's reader expect of a finished file: chunks
(zstd, lz4 or uncompressed) each followed by its message indexes, metadata records, and a
summary with schemas, channels, statistics, chunk and metadata indexes and summary offsets.
Differences from `mcap.writer.Writer`, which it otherwise follows: `add_messages` writes N
messages of one channel in one vectorised step, a chunk closes after `chunk_messages` messages
(so the loss of a killed writer is bounded by a message count) and every closed chunk goes
straight to the OS (unbuffered file): after `kill -9` all closed chunks are on disk.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections import defaultdict
from pathlib import Path

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
COMPRESSIONS = ("zstd", "lz4", "none")
# Message record: opcode u8, record length u64, channel u16, sequence u32, log_time u64, publish_time u64.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size  # 31
MESSAGE_FIXED = MESSAGE_HEAD_SIZE - 9    # record length minus data: 22


def _compressor(name: str):
    if name == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=1).compress
    if name == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if name == "none":
        return None
    raise ValueError(f"compression must be one of {COMPRESSIONS}, got {name!r}")


def _string(text: str) -> bytes:
    raw = text.encode("utf-8")
    return struct.pack("<I", len(raw)) + raw


def _record(builder_fn) -> bytes:
    builder = RecordBuilder()
    builder_fn(builder)
    return builder.end()


class McapWriter:
    """Write one MCAP file. Use as a context manager or call `finish()`.

    chunk_messages: a chunk is closed after this many messages (the most a killed writer loses);
    chunk_bytes: ... or when its uncompressed records exceed this size.
    """

    def __init__(self, path: str | os.PathLike, *, profile: str = "ros2", library: str = "cugro_ros",
                 compression: str = "zstd", chunk_messages: int = 1000, chunk_bytes: int = 8 << 20,
                 overwrite: bool = False):
        if chunk_messages < 1 or chunk_bytes < 1:
            raise ValueError(f"chunk_messages ({chunk_messages}) and chunk_bytes ({chunk_bytes}) must be >= 1")
        self.path = Path(path)
        self._compress = _compressor(compression)
        self.compression = "" if compression == "none" else compression
        self.chunk_messages = int(chunk_messages)
        self.chunk_bytes = int(chunk_bytes)
        # buffering=0: each record write reaches the OS immediately, so closed chunks survive kill -9.
        self._file = open(self.path, "wb" if overwrite else "xb", buffering=0)
        self._pos = 0
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._channel_counts: dict[int, int] = defaultdict(int)
        self._message_count = 0
        self._metadata_count = 0
        self._start_time: int | None = None
        self._end_time = 0
        self._reset_chunk()
        self.finished = False
        self._write(MAGIC + _record(Header(profile=profile, library=library).write))

    # ---- records ------------------------------------------------------------------------------

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:  # an unbuffered write may be partial
            n = self._file.write(view)
            view = view[n:]
        self._pos += len(data)

    def _reset_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._chunk_size = 0
        self._chunk_messages = 0
        self._chunk_start: int | None = None
        self._chunk_end = 0
        self._chunk_index: dict[int, list[np.ndarray]] = defaultdict(list)

    def _append(self, data: bytes) -> None:
        self._parts.append(data)
        self._chunk_size += len(data)

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        schema = Schema(id=schema_id, name=name, encoding=encoding, data=data)
        self._schemas[schema_id] = schema
        self._append(_record(schema.write))
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        if schema_id != 0 and schema_id not in self._schemas:
            raise ValueError(f"unknown schema id {schema_id}")
        channel_id = len(self._channels) + 1
        channel = Channel(id=channel_id, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self._channels[channel_id] = channel
        self._append(_record(channel.write))
        return channel_id

    def _note_times(self, lo: int, hi: int) -> None:
        self._start_time = lo if self._start_time is None else min(self._start_time, lo)
        self._end_time = max(self._end_time, hi)
        self._chunk_start = lo if self._chunk_start is None else min(self._chunk_start, lo)
        self._chunk_end = max(self._chunk_end, hi)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int | None = None,
                    sequence: int = 0) -> None:
        self._check_channel(channel_id)
        publish_time = log_time if publish_time is None else publish_time
        record = _MESSAGE_HEAD.pack(Opcode.MESSAGE, MESSAGE_FIXED + len(data), channel_id,
                                    sequence & 0xFFFFFFFF, log_time, publish_time)
        self._chunk_index[channel_id].append(np.array([[log_time, self._chunk_size]], dtype="<u8"))
        self._append(record + data)
        self._note_times(log_time, log_time)
        self._count(channel_id, 1)

    def add_messages(self, channel_id: int, log_times: np.ndarray, payloads: np.ndarray,
                     publish_times: np.ndarray | None = None, sequences: np.ndarray | None = None) -> None:
        """N messages of one channel: `payloads` is (N, S) uint8, `log_times` (N,) int ns."""
        self._check_channel(channel_id)
        payloads = np.asarray(payloads, dtype=np.uint8)
        log_times = np.asarray(log_times, dtype=np.uint64)
        n, size = payloads.shape
        if log_times.shape != (n,):
            raise ValueError(f"{n} payloads but log_times has shape {log_times.shape}")
        publish_times = log_times if publish_times is None else np.asarray(publish_times, dtype=np.uint64)
        if sequences is None:
            sequences = np.zeros(n, dtype=np.uint32)
        at = 0
        while at < n:
            room = self.chunk_messages - self._chunk_messages
            if self._chunk_size > 0 and room > 0:
                room = min(room, max(1, (self.chunk_bytes - self._chunk_size) // (MESSAGE_HEAD_SIZE + size)))
            take = min(n - at, max(room, 1))
            sl = slice(at, at + take)
            records = np.empty(take, dtype=np.dtype([
                ("op", "u1"), ("len", "<u8"), ("channel", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8"),
                ("data", "u1", (size,))]))
            records["op"] = Opcode.MESSAGE
            records["len"] = MESSAGE_FIXED + size
            records["channel"] = channel_id
            records["seq"] = np.asarray(sequences[sl]).astype(np.int64) & 0xFFFFFFFF
            records["log"] = log_times[sl]
            records["pub"] = publish_times[sl]
            records["data"] = payloads[sl]
            offsets = self._chunk_size + np.arange(take, dtype=np.uint64) * records.itemsize
            self._chunk_index[channel_id].append(np.stack([log_times[sl], offsets], axis=1).astype("<u8"))
            self._append(records.tobytes())
            lt = log_times[sl]
            self._note_times(int(lt.min()), int(lt.max()))
            self._count(channel_id, take)
            at += take

    def _check_channel(self, channel_id: int) -> None:
        if self.finished:
            raise ValueError(f"{self.path} is already finished")
        if channel_id not in self._channels:
            raise ValueError(f"unknown channel id {channel_id}")

    def _count(self, channel_id: int, n: int) -> None:
        self._channel_counts[channel_id] += n
        self._message_count += n
        self._chunk_messages += n
        if self._chunk_messages >= self.chunk_messages or self._chunk_size >= self.chunk_bytes:
            self.flush()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A metadata record (string -> string), written at once between chunks."""
        record = _record(Metadata(name=name, metadata={str(k): str(v) for k, v in data.items()}).write)
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(record), name=name))
        self._metadata_count += 1
        self._write(record)

    def flush(self) -> None:
        """Close the open chunk (if it holds messages): write it and its message indexes."""
        if self._chunk_messages == 0:
            return
        raw = b"".join(self._parts)
        data = self._compress(raw) if self._compress else raw
        compression = _string(self.compression)
        body = struct.pack("<QQQI", self._chunk_start, self._chunk_end, len(raw), zlib.crc32(raw)) + compression \
            + struct.pack("<Q", len(data))
        chunk_head = struct.pack("<BQ", Opcode.CHUNK, len(body) + len(data)) + body
        chunk_offset = self._pos
        chunk_length = len(chunk_head) + len(data)
        index_offsets, index_parts, at = {}, [], chunk_offset + chunk_length
        for channel_id, blocks in self._chunk_index.items():
            pairs = np.concatenate(blocks).tobytes()
            record = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + len(pairs), channel_id, len(pairs)) + pairs
            index_offsets[channel_id] = at
            index_parts.append(record)
            at += len(record)
        self._write(b"".join([chunk_head, data, *index_parts]))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=chunk_offset, chunk_length=chunk_length, message_index_offsets=index_offsets,
            message_index_length=at - chunk_offset - chunk_length, compression=self.compression,
            compressed_size=len(data), uncompressed_size=len(raw),
        ))
        # Schema/channel records registered after the last message wait for the next chunk; the
        # summary repeats them anyway.
        self._reset_chunk()

    def finish(self) -> Path:
        """Close the last chunk, write the summary and footer, close the file."""
        if self.finished:
            return self.path
        self.flush()
        self._write(_record(DataEnd(data_section_crc=0).write))
        summary_start = self._pos
        builder = RecordBuilder()
        offsets = []

        def group(opcode: Opcode, records) -> None:
            start = builder.count
            for r in records:
                r.write(builder)
            if builder.count > start:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=builder.count - start))

        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            message_count=self._message_count, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=self._metadata_count, chunk_count=len(self._chunk_indexes),
            message_start_time=self._start_time or 0, message_end_time=self._end_time,
            channel_message_counts=dict(self._channel_counts),
        )])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc)
        self._write(summary + _record(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                             summary_crc=crc).write) + MAGIC)
        os.fsync(self._file.fileno())
        self._file.close()
        self.finished = True
        return self.path

    def abandon(self) -> None:
        """Close the file without finishing it (tests of crash recovery; error paths)."""
        if not self._file.closed:
            self._file.close()

    @property
    def message_count(self) -> int:
        return self._message_count

    def __enter__(self) -> McapWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finish()
        else:
            self.abandon()
