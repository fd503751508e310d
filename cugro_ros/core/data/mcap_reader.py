"""Vectorised reading of the messages of one channel from a finished, indexed MCAP file.

For each chunk it reads the chunk record and its message index in one `read`, decompresses the
chunk, and takes the channel's messages at the offsets listed by the index. Messages of equal
size (a task's transitions) come out per chunk as one (N, size) uint8 array: a reshaped view when they
are contiguous, one fancy-indexing gather otherwise; no Python object per message. Every step
checks what it reads and raises `McapFormatError` naming the file and the record.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, ChunkIndex, Metadata, Schema, Statistics

from cugro_ros.core.data.mcap_writer import MAGIC, MESSAGE_FIXED, MESSAGE_HEAD_SIZE

_FOOTER_SIZE = 1 + 8 + 8 + 8 + 4
_CHUNK_FIXED = struct.Struct("<BQQQQI")   # opcode, length, start, end, uncompressed size, crc


class McapFormatError(ValueError):
    """The file is not a finished, indexed MCAP file, or a record in it is malformed."""


class UnfinishedFileError(McapFormatError):
    """The file has no footer: its writer stopped before finishing it (e.g. `kill -9`)."""


def _decompressor(name: str):
    if name == "":
        return lambda data, size: data
    if name == "zstd":
        import zstandard

        d = zstandard.ZstdDecompressor()
        return lambda data, size: d.decompress(data, max_output_size=size)
    if name == "lz4":
        import lz4.frame

        return lambda data, size: lz4.frame.decompress(data)
    raise McapFormatError(f"unsupported chunk compression {name!r}")


class McapFile:
    """A finished MCAP file opened for indexed reading (`with McapFile(path) as f: ...`)."""

    def __init__(self, path: str | os.PathLike, *, validate_crcs: bool = True):
        self.path = Path(path)
        self.validate_crcs = validate_crcs
        try:
            self._f = open(self.path, "rb")
        except OSError as exc:
            raise McapFormatError(f"{self.path}: cannot open: {exc.strerror}") from exc
        try:
            self._open()
        except BaseException:
            self._f.close()
            raise

    def _open(self) -> None:
        self.size = os.fstat(self._f.fileno()).st_size
        head = self._f.read(len(MAGIC))
        if head != MAGIC:
            raise McapFormatError(f"{self.path} is not an MCAP file (it starts with {head[:8]!r})")
        self._f.seek(max(0, self.size - len(MAGIC)))
        if self.size < 2 * len(MAGIC) + _FOOTER_SIZE or self._f.read(len(MAGIC)) != MAGIC:
            raise UnfinishedFileError(
                f"{self.path} is not a finished MCAP file: it has no footer, so its writer stopped before "
                f"finishing it (killed or crashed). Run `cugro dataset recover {self.path}` to write a finished "
                f"copy with every complete chunk.")
        self._f.seek(0)
        try:
            reader = SeekingReader(self._f, validate_crcs=self.validate_crcs)
            self.header = reader.get_header()
            summary = reader.get_summary()
        except (McapError, ValueError, EOFError, struct.error) as exc:
            raise McapFormatError(f"{self.path}: cannot read the MCAP header/summary: {exc}") from exc
        if summary is None:
            raise McapFormatError(f"{self.path} has no summary section (no index); `cugro dataset recover "
                                  f"{self.path}` rewrites it with one")
        self.schemas: dict[int, Schema] = summary.schemas
        self.channels: dict[int, Channel] = summary.channels
        self.statistics: Statistics | None = summary.statistics
        self.chunk_indexes: list[ChunkIndex] = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        try:
            self.metadata: list[Metadata] = list(reader.iter_metadata())
        except (McapError, ValueError, EOFError, struct.error) as exc:
            raise McapFormatError(f"{self.path}: a metadata record is unreadable: {exc}") from exc
        for c in self.chunk_indexes:
            end = c.chunk_start_offset + c.chunk_length + c.message_index_length
            if end > self.size:
                raise McapFormatError(f"{self.path}: the chunk at byte {c.chunk_start_offset} ends past the end "
                                      f"of the file ({end} > {self.size} bytes): the file is truncated")

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def metadata_dict(self) -> dict[str, dict[str, str]]:
        """name -> key/value map (a later record of the same name wins)."""
        out: dict[str, dict[str, str]] = {}
        for m in self.metadata:
            out.setdefault(m.name, {}).update(m.metadata)
        return out

    def channel_count(self, channel_id: int) -> int | None:
        if self.statistics is None:
            return None
        return self.statistics.channel_message_counts.get(channel_id, 0)

    # ---- chunks ----------------------------------------------------------------------------

    def _chunk(self, index: ChunkIndex) -> tuple[np.ndarray, bytes]:
        """(uncompressed records as uint8, raw message index bytes) of one chunk."""
        self._f.seek(index.chunk_start_offset)
        blob = self._f.read(index.chunk_length + index.message_index_length)
        where = f"{self.path}: chunk at byte {index.chunk_start_offset}"
        if len(blob) != index.chunk_length + index.message_index_length:
            raise McapFormatError(f"{where} is cut short: the file is truncated")
        try:
            opcode, length, _, _, usize, crc = _CHUNK_FIXED.unpack_from(blob, 0)
            (clen,) = struct.unpack_from("<I", blob, _CHUNK_FIXED.size)
            compression = blob[_CHUNK_FIXED.size + 4:_CHUNK_FIXED.size + 4 + clen].decode()
            at = _CHUNK_FIXED.size + 4 + clen
            (rlen,) = struct.unpack_from("<Q", blob, at)
        except (struct.error, UnicodeDecodeError) as exc:
            raise McapFormatError(f"{where} has a malformed header: {exc}") from exc
        if opcode != 0x06 or 9 + length != index.chunk_length or at + 8 + rlen != index.chunk_length:
            raise McapFormatError(f"{where} is not a chunk record of the indexed length")
        try:
            raw = _decompressor(compression)(memoryview(blob)[at + 8:at + 8 + rlen], usize)
        except McapFormatError:
            raise
        except Exception as exc:  # zstd/lz4 raise their own error types
            raise McapFormatError(f"{where} does not decompress ({compression}): {exc}") from exc
        if len(raw) != usize:
            raise McapFormatError(f"{where} decompresses to {len(raw)} bytes, its header says {usize}")
        if self.validate_crcs and crc != 0 and zlib.crc32(raw) != crc:
            raise McapFormatError(f"{where} fails its CRC check: the data is corrupted")
        return np.frombuffer(raw, dtype=np.uint8), blob[index.chunk_length:]

    def _offsets(self, index: ChunkIndex, indexes: bytes, records: np.ndarray, channel_id: int) -> np.ndarray:
        """Offsets of `channel_id`'s message records inside the uncompressed chunk."""
        where = f"{self.path}: chunk at byte {index.chunk_start_offset}"
        if not index.message_index_offsets:
            return _scan_records(records, channel_id, where)
        if channel_id not in index.message_index_offsets:
            return np.zeros(0, dtype=np.uint64)
        at = index.message_index_offsets[channel_id] - index.chunk_start_offset - index.chunk_length
        try:
            opcode, _, cid, nbytes = struct.unpack_from("<BQHI", indexes, at)
        except struct.error as exc:
            raise McapFormatError(f"{where}: its message index is cut short") from exc
        if opcode != 0x07 or cid != channel_id or nbytes % 16 or at + 15 + nbytes > len(indexes):
            raise McapFormatError(f"{where}: malformed message index for channel {channel_id}")
        pairs = np.frombuffer(indexes, dtype="<u8", count=nbytes // 8, offset=at + 15).reshape(-1, 2)
        return np.sort(pairs[:, 1])  # record order = the order the messages were written

    def read_messages(self, channel_id: int) -> list[tuple[int, bytes]]:
        """(log_time, payload) of every message of a (small) channel, in file order."""
        out = []
        for index in self.chunk_indexes:
            if index.message_index_offsets and channel_id not in index.message_index_offsets:
                continue
            records, indexes = self._chunk(index)
            where = f"{self.path}: chunk at byte {index.chunk_start_offset}"
            for at in self._offsets(index, indexes, records, channel_id).tolist():
                if at + MESSAGE_HEAD_SIZE > len(records):
                    raise McapFormatError(f"{where}: a message record runs past the end of its chunk")
                opcode, length, cid, _, log_time, _ = struct.unpack_from("<BQHIQQ", records, at)
                if opcode != 0x05 or cid != channel_id or length < MESSAGE_FIXED or at + 9 + length > len(records):
                    raise McapFormatError(f"{where}: the message index points at a record that is not a "
                                          f"message of channel {channel_id}")
                out.append((log_time, records[at + MESSAGE_HEAD_SIZE:at + 9 + length].tobytes()))
        return out

    def iter_channel_blocks(self, channel_id: int):
        """Yield (log_times, rows) per chunk for a channel of fixed-size messages (bounded memory)."""
        for index in self.chunk_indexes:
            if index.message_index_offsets and channel_id not in index.message_index_offsets:
                continue
            records, indexes = self._chunk(index)
            offsets = self._offsets(index, indexes, records, channel_id)
            if len(offsets) == 0:
                continue
            where = f"{self.path}: chunk at byte {index.chunk_start_offset}"
            lengths = np.ascontiguousarray(_gather(records, offsets + 1, 8, where)).view("<u8").ravel()
            size = int(lengths[0]) - MESSAGE_FIXED
            if np.any(lengths != lengths[0]):
                k = int(np.flatnonzero(lengths != lengths[0])[0])
                raise McapFormatError(f"{where}: message {k} of channel {channel_id} is "
                                      f"{int(lengths[k]) - MESSAGE_FIXED} bytes, the others {size}")
            if size < 0 or int(offsets.max()) + MESSAGE_HEAD_SIZE + size > len(records):
                raise McapFormatError(f"{where}: a message record runs past the end of its chunk")
            block = _gather(records, offsets, MESSAGE_HEAD_SIZE + size, where)
            if np.any(block[:, 0] != 0x05) or np.any(block[:, 9:11].copy().view("<u2").ravel() != channel_id):
                raise McapFormatError(f"{where}: the message index points at a record that is not a message "
                                      f"of channel {channel_id}")
            yield block[:, 15:23].copy().view("<u8").ravel(), block[:, MESSAGE_HEAD_SIZE:]


def _gather(buf: np.ndarray, offsets: np.ndarray, width: int, where: str) -> np.ndarray:
    """(N, width) bytes starting at each offset: a view if evenly spaced by `width`, else a copy."""
    n = len(offsets)
    offsets = offsets.astype(np.int64)
    if n == 0:
        return np.zeros((0, width), dtype=np.uint8)
    if int(offsets[-1]) + width > len(buf) or int(offsets.min()) < 0:
        raise McapFormatError(f"{where}: a record runs past the end of its chunk")
    first = int(offsets[0])
    if n == 1 or (np.all(np.diff(offsets) == offsets[1] - offsets[0]) and offsets[1] - offsets[0] == width):
        return buf[first:first + n * width].reshape(n, width)
    if np.all(np.diff(offsets) == offsets[1] - offsets[0]) and offsets[1] > offsets[0] + width - 1:
        stride = int(offsets[1] - offsets[0])
        return np.lib.stride_tricks.as_strided(buf[first:], shape=(n, width), strides=(stride, 1), writeable=False)
    return buf[offsets[:, None] + np.arange(width)]


def _scan_records(records: np.ndarray, channel_id: int, where: str) -> np.ndarray:
    """Message offsets of a channel found by walking the chunk's records (chunks without index)."""
    raw = records.tobytes()
    out, at = [], 0
    while at < len(raw):
        if at + 9 > len(raw):
            raise McapFormatError(f"{where}: a record header is cut short at byte {at}")
        opcode, length = struct.unpack_from("<BQ", raw, at)
        if at + 9 + length > len(raw):
            raise McapFormatError(f"{where}: the record at byte {at} runs past the end of its chunk")
        if opcode == 0x05 and struct.unpack_from("<H", raw, at + 9)[0] == channel_id:
            out.append(at)
        at += 9 + length
    return np.array(out, dtype=np.uint64)
