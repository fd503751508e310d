"""Reading a mapped vector out of a message, and writing an action into one.

A message is anything with the ROS attribute names: an rclpy message instance or a message that rosbags
deserialised (both spell every field the same; sequences are array.array, lists or numpy arrays). Values
come out as float64 exactly as the message holds them. A value no dataset or model may take (NaN, inf, or
beyond float32's range, the dtype the networks compute in) is refused with FieldError, as is a message
that lacks a mapped joint, field or entry.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from cugro_ros.core.bridge.mapping import FLOAT64_MULTI_ARRAY, JOINT_STATE, ActionSink, ObservationSource
from cugro_ros.core.finite import FLOAT32_MAX


class FieldError(ValueError):
    """A message that does not give the mapped values; names the topic and the field or joint."""


def extract(source: ObservationSource, msg: Any) -> np.ndarray:
    """The source's entries of `msg` as a float64 vector of `source.size` entries."""
    if source.type == JOINT_STATE:
        values = _joint_values(source, msg)
    elif source.type == FLOAT64_MULTI_ARRAY:
        values = _array_values(source, msg)
    else:
        values = np.array([read_float(msg, path, source.topic) for path in source.fields], dtype=np.float64)
    _check_values(values, source.topic, lambda i: _label(source, i))
    return values


def read_float(msg: Any, path: str, topic: str) -> float:
    """The float at dotted `path` of `msg` (NaN and inf are returned; extract refuses them)."""
    value = msg
    for part in path.split("."):
        try:
            value = getattr(value, part)
        except AttributeError:
            raise FieldError(f"{topic}: message {type(msg).__name__} has no field '{path}'") from None
    try:
        return float(value)
    except (TypeError, ValueError):
        raise FieldError(f"{topic}: field '{path}' is {type(value).__name__}, not a number") from None


def fill_action(sink: ActionSink, msg: Any, action: np.ndarray) -> None:
    """Set the action on `msg`, a fresh instance of the sink's type (JointState: `name` and the one field)."""
    values = np.asarray(action, dtype=np.float64)
    if values.shape != (sink.size,):
        raise FieldError(f"{sink.topic}: action of shape {values.shape}; the mapping's action has {sink.size} "
                         "entries")
    _check_values(values, sink.topic, lambda i: _label(sink.as_source(), i))
    if sink.type == FLOAT64_MULTI_ARRAY:
        msg.data = values.copy()
    elif sink.type == JOINT_STATE:
        msg.name = list(sink.joints)
        setattr(msg, sink.fields[0], values.copy())
    else:
        for path, value in zip(sink.fields, values.tolist(), strict=True):
            *parents, last = path.split(".")
            target = msg
            for part in parents:
                target = getattr(target, part)
            setattr(target, last, value)


def header_stamp_s(msg: Any) -> float | None:
    """header.stamp in seconds, or None for a message without a header."""
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None:
        return None
    return stamp.sec + stamp.nanosec * 1e-9


# ---- the message kinds ----------------------------------------------------------------------------------


def _joint_values(source: ObservationSource, msg: Any) -> np.ndarray:
    names = tuple(msg.name)
    order = _joint_order(source.joints, names)
    if isinstance(order, str):
        raise FieldError(order.replace("{topic}", source.topic))
    parts = []
    for field in source.fields:
        column = getattr(msg, field)
        if len(column) != len(names):
            raise FieldError(f"{source.topic}: JointState {field} has {len(column)} entries for {len(names)} joint "
                             "names")
        parts.append(np.asarray(column, dtype=np.float64)[list(order)])
    return np.concatenate(parts)


@functools.lru_cache(maxsize=256)
def _joint_order(wanted: tuple[str, ...], names: tuple[str, ...]) -> tuple[int, ...] | str:
    """Where each wanted joint is in the message's names (cached: a publisher keeps its order), or the
    problem as a message with a {topic} field."""
    where = {}
    for i, name in enumerate(names):
        if name in where:
            return f"{{topic}}: JointState names joint '{name}' twice"
        where[name] = i
    for name in wanted:
        if name not in where:
            return f"joint '{name}' missing from {{topic}} (the JointState names: {', '.join(names) or 'none'})"
    return tuple(where[name] for name in wanted)


def _array_values(source: ObservationSource, msg: Any) -> np.ndarray:
    offset = getattr(getattr(msg, "layout", None), "data_offset", 0)
    if offset:
        raise FieldError(f"{source.topic}: Float64MultiArray with layout.data_offset {offset}; only a flat data "
                         "(offset 0) is read")
    data = np.asarray(msg.data, dtype=np.float64)
    if source.indices:
        if len(data) <= max(source.indices):
            raise FieldError(f"{source.topic}: data has {len(data)} entries; the mapping takes entry "
                             f"{max(source.indices)}")
        return data[list(source.indices)]
    if len(data) != source.size:
        raise FieldError(f"{source.topic}: data has {len(data)} entries; the mapping says size {source.size}")
    return data.copy()   # not a view into the message


def _label(source: ObservationSource, i: int) -> str:
    if source.type == JOINT_STATE:
        field, joint = divmod(i, len(source.joints))
        return f"{source.fields[field]} of joint '{source.joints[joint]}'"
    if source.type == FLOAT64_MULTI_ARRAY:
        return f"data[{source.indices[i] if source.indices else i}]"
    return source.fields[i]


def _check_values(values: np.ndarray, topic: str, label) -> None:
    finite = np.isfinite(values)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise FieldError(f"{topic}: {label(i)} is {values[i]}, not a finite number")
    big = np.abs(values) > FLOAT32_MAX
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise FieldError(f"{topic}: {label(i)} is {values[i]:.4g}, beyond float32's range (the models' dtype)")
