"""CDR (XCDR1, little endian) of the two message types a dataset file holds, vectorised.

A transition is a `std_msgs/Float64MultiArray` whose layout labels the fields (core/transition.py).
Its CDR is, after the 4-byte encapsulation header (offsets below are relative to its end):

    uint32 dim count
    per dim: uint32 label length (incl. NUL), label bytes, NUL, pad to 4, uint32 size, uint32 stride
    uint32 data_offset
    uint32 data length
    pad to 8
    float64 data[width]

Within one task every transition has the same layout, so every message has the same bytes up
to the float data: `TransitionCdr.header`. Fast-CDR leaves padding bytes uninitialised, so the
header comes with a mask of the bytes that carry meaning, and only those are compared.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from cugro_ros.core.transition import TransitionLayout

CDR_LE = b"\x00\x01\x00\x00"   # encapsulation: plain CDR, little endian, no options
_ENCAPSULATION = 4


class CdrError(ValueError):
    """Bytes that are not the expected CDR message."""


@dataclass(frozen=True, eq=False)
class TransitionCdr:
    """The byte layout of one task's transition messages."""

    layout: TransitionLayout
    header: bytes          # everything before the float64 data; padding bytes zeroed
    mask: np.ndarray       # (len(header),) bool: True where the byte is not padding

    @property
    def header_size(self) -> int:
        return len(self.header)

    @property
    def size(self) -> int:
        """Bytes of one serialized transition message."""
        return len(self.header) + 8 * self.layout.width


class _HeaderBuilder:
    def __init__(self) -> None:
        self.out = bytearray(CDR_LE)
        self.mask = [True] * _ENCAPSULATION

    def _put(self, data: bytes) -> None:
        self.out += data
        self.mask += [True] * len(data)

    def align(self, n: int) -> None:
        pad = (-(len(self.out) - _ENCAPSULATION)) % n
        self.out += b"\x00" * pad
        self.mask += [False] * pad

    def u32(self, value: int) -> None:
        self.align(4)
        self._put(struct.pack("<I", value))

    def string(self, text: str) -> None:
        raw = text.encode("utf-8") + b"\x00"
        self.u32(len(raw))
        self._put(raw)


def transition_cdr(layout: TransitionLayout, dims: list[tuple[str, int, int]] | None = None) -> TransitionCdr:
    """The CDR header (and its padding mask) of every transition message with this layout (`dims`: as
    received, e.g. a file's legacy per-field form; default: `layout.dims()`, what writers produce)."""
    b = _HeaderBuilder()
    dims = layout.dims() if dims is None else dims
    b.u32(len(dims))
    for label, size, stride in dims:
        b.string(label)
        b.u32(size)
        b.u32(stride)
    b.u32(0)                 # data_offset
    b.u32(layout.width)      # float64[] length
    b.align(8)
    return TransitionCdr(layout, bytes(b.out), np.array(b.mask, dtype=bool))


class _Cursor:
    def __init__(self, buf: bytes, what: str):
        self.buf, self.pos, self.what = buf, _ENCAPSULATION, what

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - _ENCAPSULATION)) % n

    def u32(self) -> int:
        self.align(4)
        if self.pos + 4 > len(self.buf):
            raise CdrError(f"{self.what} ends after {len(self.buf)} bytes, inside a uint32 at byte {self.pos}")
        (value,) = struct.unpack_from("<I", self.buf, self.pos)
        self.pos += 4
        return value

    def string(self) -> str:
        n = self.u32()
        if n == 0 or self.pos + n > len(self.buf) or self.buf[self.pos + n - 1] != 0:
            raise CdrError(f"{self.what} has a malformed string of length {n} at byte {self.pos}")
        raw = bytes(self.buf[self.pos:self.pos + n - 1])
        self.pos += n
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"{self.what} has a string that is not UTF-8 at byte {self.pos - n}") from exc


def _check_encapsulation(buf: bytes, what: str) -> None:
    if len(buf) < _ENCAPSULATION:
        raise CdrError(f"{what} is {len(buf)} bytes, shorter than the CDR encapsulation header")
    if bytes(buf[:2]) == b"\x00\x00":
        raise CdrError(f"{what} is big-endian CDR; only little-endian CDR is supported")
    if bytes(buf[:2]) != CDR_LE[:2]:
        raise CdrError(f"{what} does not start with a CDR encapsulation header (got {bytes(buf[:4]).hex()})")


def parse_transition_header(buf: bytes, what: str = "transition message") -> TransitionCdr:
    """Read the layout from one serialized transition; raises CdrError on anything unexpected."""
    _check_encapsulation(buf, what)
    cur = _Cursor(buf, what)
    n_dims = cur.u32()
    if n_dims > 64:
        raise CdrError(f"{what} declares {n_dims} layout dimensions")
    dims = []
    for _ in range(n_dims):
        label = cur.string()
        dims.append((label, cur.u32(), cur.u32()))
    data_offset = cur.u32()
    n_data = cur.u32()
    cur.align(8)
    try:
        layout = TransitionLayout.from_dims(dims)
    except ValueError as exc:
        raise CdrError(f"{what}: {exc}") from exc
    if data_offset != 0:
        raise CdrError(f"{what} has layout.data_offset={data_offset}, transitions use 0")
    if n_data != layout.width:
        raise CdrError(f"{what} carries {n_data} values, its layout says {layout.width}")
    cdr = transition_cdr(layout, dims)
    if cur.pos != cdr.header_size or len(buf) != cdr.size:
        raise CdrError(f"{what} is {len(buf)} bytes, a transition with this layout is {cdr.size}")
    header = np.frombuffer(buf, np.uint8, cdr.header_size)
    expected = np.frombuffer(cdr.header, np.uint8)
    if np.any((header != expected) & cdr.mask):
        raise CdrError(f"{what} header bytes do not match its own layout")
    return cdr


def encode_transitions(cdr: TransitionCdr, data: np.ndarray) -> np.ndarray:
    """(N, width) float64 -> (N, cdr.size) uint8: the serialized messages, padding zeroed."""
    data = np.ascontiguousarray(data, dtype="<f8")
    if data.ndim != 2 or data.shape[1] != cdr.layout.width:
        raise ValueError(f"transition data has shape {data.shape}, layout width is {cdr.layout.width}")
    out = np.empty((len(data), cdr.size), dtype=np.uint8)
    out[:, :cdr.header_size] = np.frombuffer(cdr.header, np.uint8)
    out[:, cdr.header_size:] = data.view(np.uint8).reshape(len(data), -1)
    return out


def header_mismatch(cdr: TransitionCdr, rows: np.ndarray) -> np.ndarray:
    """Indices of the rows (N, cdr.size) whose meaningful header bytes differ from `cdr.header`."""
    cols = np.flatnonzero(cdr.mask)
    expected = np.frombuffer(cdr.header, np.uint8)[cols]
    return np.flatnonzero(np.any(rows[:, cols] != expected, axis=1))


def decode_transitions(cdr: TransitionCdr, rows: np.ndarray) -> np.ndarray:
    """(N, cdr.size) uint8 serialized transitions -> (N, width) float64; raises CdrError on a
    message whose layout bytes differ (naming its row)."""
    if rows.ndim != 2 or rows.shape[1] != cdr.size:
        raise CdrError(f"transition rows have shape {rows.shape}, messages of this layout are {cdr.size} bytes")
    bad = header_mismatch(cdr, rows)
    if len(bad):
        raise CdrError(f"transition {int(bad[0])} (and {len(bad) - 1} more) has a different layout header")
    data = np.ascontiguousarray(rows[:, cdr.header_size:])
    return data.view("<f8").reshape(len(rows), cdr.layout.width)


def encode_string(text: str) -> bytes:
    """CDR of a std_msgs/String."""
    raw = text.encode("utf-8") + b"\x00"
    return CDR_LE + struct.pack("<I", len(raw)) + raw


def decode_string(buf: bytes, what: str = "String message") -> str:
    _check_encapsulation(buf, what)
    return _Cursor(buf, what).string()
