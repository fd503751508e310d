"""The mapping file: which standard topics make a task's observation, where its action goes, what its reward is.

One YAML file serves the live nodes (observation in, action out) and the bag import (every topic in).
`load_mapping(path)` checks it whole before anything runs: unknown keys (with the nearest known one),
types outside the supported lists, and field paths that do not exist or are not floats in the type,
looked up in the ROS 2 Jazzy message definitions that `rosbags` ships (no ROS needed). Every error is
one line naming the file and the key. The form: docs/mapping.md.
"""

from __future__ import annotations

import difflib
import functools
import os
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

JOINT_STATE = "sensor_msgs/msg/JointState"
ODOMETRY = "nav_msgs/msg/Odometry"
IMU = "sensor_msgs/msg/Imu"
TWIST = "geometry_msgs/msg/Twist"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
FLOAT64 = "std_msgs/msg/Float64"
FLOAT32 = "std_msgs/msg/Float32"
BOOL = "std_msgs/msg/Bool"

OBSERVATION_TYPES = (JOINT_STATE, ODOMETRY, IMU, TWIST, FLOAT64_MULTI_ARRAY)
ACTION_TYPES = (FLOAT64_MULTI_ARRAY, TWIST, JOINT_STATE)
REWARD_TYPES = (FLOAT64, FLOAT32)
EPISODE_END_TYPES = (BOOL,)
HEADER_TYPES = frozenset({JOINT_STATE, ODOMETRY, IMU})   # the supported types that carry header.stamp
JOINT_FIELDS = ("position", "velocity", "effort")
TIME_RULES = ("receipt", "header")

TOP_KEYS = ("observation", "max_age_s", "time", "action", "reward", "episode_end", "alignment")
SOURCE_KEYS = ("topic", "type", "joints", "fields", "size", "indices")
ACTION_KEYS = ("topic", "type", "fields", "joints", "field", "size")
REWARD_KEYS = ("topic", "type", "field", "function")
EPISODE_END_KEYS = ("topic", "type", "kind")
EPISODE_END_KINDS = ("truncated", "terminated")
ALIGNMENT_KEYS = ("tolerance_s", "max_gap_s")

DEFAULT_MAX_AGE_S = 0.5
DEFAULT_MAX_GAP_S = 1.0
MAX_SIZE = 100_000
_TOPIC = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*\Z")
_REFERENCE = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*\Z")


class MappingError(ValueError):
    """A mapping file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class ObservationSource:
    """One topic's part of the observation vector (`size` entries, in the order the fields say)."""

    topic: str
    type: str
    fields: tuple[str, ...]
    joints: tuple[str, ...] = ()
    indices: tuple[int, ...] = ()
    size: int = 0   # entries this source contributes (parse_mapping sets it)


@dataclass(frozen=True)
class ActionSink:
    """Where the action vector goes (and, in a recording or bag, where it is read from)."""

    topic: str
    type: str
    fields: tuple[str, ...]
    joints: tuple[str, ...] = ()
    size: int = 0   # entries of the action (parse_mapping sets it)

    def as_source(self) -> ObservationSource:
        """The same message read back as a vector (the action of a recorded step)."""
        return ObservationSource(self.topic, self.type, self.fields, self.joints, (), self.size)


@dataclass(frozen=True)
class RewardSource:
    """The reward: a topic's float field, or a function 'module:function' called fn(obs, action, next_obs)."""

    topic: str = ""
    type: str = ""
    field: str = "data"
    function: str = ""


@dataclass(frozen=True)
class EpisodeEndSource:
    """A std_msgs/Bool topic: `true` ends the episode at the step it arrives in. `kind`: what the end means
    for the last step: truncated (a time limit or a reset: the episode could have gone on) or terminated
    (the task itself ended there: no reward follows, e.g. a fall)."""

    topic: str
    type: str = BOOL
    kind: str = "truncated"


@dataclass(frozen=True)
class IOMapping:
    observation: tuple[ObservationSource, ...]
    max_age_s: float
    time: str
    action: ActionSink
    reward: RewardSource | None
    episode_end: EpisodeEndSource | None
    tolerance_s: float
    source: str
    max_gap_s: float = DEFAULT_MAX_GAP_S

    @property
    def observation_size(self) -> int:
        return sum(s.size for s in self.observation)

    @property
    def action_size(self) -> int:
        return self.action.size

    def topics(self) -> list[tuple[str, str]]:
        """(topic, type) of every topic a recording or an import reads: observation sources, the action,
        the reward topic and the episode end, each once, in that order."""
        pairs = [(s.topic, s.type) for s in self.observation] + [(self.action.topic, self.action.type)]
        if self.reward is not None and self.reward.topic:
            pairs.append((self.reward.topic, self.reward.type))
        if self.episode_end is not None:
            pairs.append((self.episode_end.topic, self.episode_end.type))
        return list(dict.fromkeys(pairs))


def load_mapping(path: str | os.PathLike) -> IOMapping:
    """Read and check a mapping file (YAML, safe loader)."""
    from cugro_ros.core.files import read_yaml

    return parse_mapping(read_yaml(path, "mapping file", MappingError), os.fspath(path))


def parse_mapping(data: Any, source: str) -> IOMapping:
    """Check a mapping's content (`source` names it in errors: the file path)."""
    _check_keys(data, TOP_KEYS, source, "")
    for key in ("observation", "action"):
        if data.get(key) is None:
            raise MappingError(f"{source}: {key}: required")
    observation = data["observation"]
    if not isinstance(observation, list) or not observation:
        raise MappingError(f"{source}: observation: must be a non-empty list of sources")
    sources = tuple(_observation_source(s, source, f"observation[{i}]") for i, s in enumerate(observation))
    max_age_s = _seconds(data.get("max_age_s", DEFAULT_MAX_AGE_S), source, "max_age_s")
    time_rule = data.get("time", "receipt")
    if time_rule not in TIME_RULES:
        raise MappingError(f"{source}: time: must be one of {', '.join(TIME_RULES)}, got {time_rule!r}"
                           + _did_you_mean(str(time_rule), TIME_RULES))
    action = _action_sink(data["action"], source, "action")
    reward = None if data.get("reward") is None else _reward(data["reward"], source, "reward")
    end = None if data.get("episode_end") is None else _episode_end(data["episode_end"], source, "episode_end")
    alignment = {} if data.get("alignment") is None else data["alignment"]
    _check_keys(alignment, ALIGNMENT_KEYS, source, "alignment")
    tolerance_s = _seconds(alignment.get("tolerance_s", max_age_s), source, "alignment.tolerance_s")
    max_gap_s = _seconds(alignment.get("max_gap_s", DEFAULT_MAX_GAP_S), source, "alignment.max_gap_s")
    _check_topics(sources, action, reward, end, source)
    return IOMapping(sources, max_age_s, time_rule, action, reward, end, tolerance_s, source, max_gap_s)


# ---- the parts ------------------------------------------------------------------------------------------


def _observation_source(data: Any, source: str, where: str) -> ObservationSource:
    _check_keys(data, SOURCE_KEYS, source, where)
    topic = _topic(data, source, where)
    type_name = _type(data, OBSERVATION_TYPES, "an observation source", source, where)
    if type_name == JOINT_STATE:
        _refuse(data, ("size", "indices"), source, where, "a JointState source picks joints and fields")
        joints = _names(data.get("joints"), source, f"{where}.joints")
        fields = _names(data.get("fields"), source, f"{where}.fields")
        for i, name in enumerate(fields):
            if name not in JOINT_FIELDS:
                raise MappingError(f"{source}: {where}.fields[{i}]: '{name}' is not a JointState field; one of "
                                   f"{', '.join(JOINT_FIELDS)}" + _did_you_mean(name, JOINT_FIELDS))
        return ObservationSource(topic, type_name, fields, joints, (), len(joints) * len(fields))
    if type_name == FLOAT64_MULTI_ARRAY:
        _refuse(data, ("joints", "fields"), source, where, "a Float64MultiArray source takes `size` or `indices`")
        if (data.get("size") is None) == (data.get("indices") is None):
            raise MappingError(f"{source}: {where}: needs exactly one of size (the length data must have) or "
                               "indices (the entries of data to take)")
        if data.get("indices") is not None:
            indices = _indices(data["indices"], source, f"{where}.indices")
            return ObservationSource(topic, type_name, ("data",), (), indices, len(indices))
        return ObservationSource(topic, type_name, ("data",), (), (), _count(data["size"], source, f"{where}.size"))
    _refuse(data, ("joints", "size", "indices"), source, where, f"a {type_name} source takes `fields`")
    fields = _names(data.get("fields"), source, f"{where}.fields")
    for i, path in enumerate(fields):
        check_float_path(type_name, path, source, f"{where}.fields[{i}]")
    return ObservationSource(topic, type_name, fields, (), (), len(fields))


def _action_sink(data: Any, source: str, where: str) -> ActionSink:
    _check_keys(data, ACTION_KEYS, source, where)
    topic = _topic(data, source, where)
    type_name = _type(data, ACTION_TYPES, "an action", source, where)
    if type_name == FLOAT64_MULTI_ARRAY:
        _refuse(data, ("fields", "joints", "field"), source, where, "a Float64MultiArray action takes `size`")
        if data.get("size") is None:
            raise MappingError(f"{source}: {where}.size: required (the length of the command's data)")
        return ActionSink(topic, type_name, ("data",), (), _count(data["size"], source, f"{where}.size"))
    if type_name == JOINT_STATE:
        _refuse(data, ("fields", "size"), source, where, "a JointState action takes `joints` and one `field`")
        joints = _names(data.get("joints"), source, f"{where}.joints")
        field = data.get("field")
        if field not in JOINT_FIELDS:
            raise MappingError(f"{source}: {where}.field: must be one of {', '.join(JOINT_FIELDS)}, got {field!r}"
                               + _did_you_mean(str(field), JOINT_FIELDS))
        return ActionSink(topic, type_name, (field,), joints, len(joints))
    _refuse(data, ("joints", "field", "size"), source, where, "a Twist action takes `fields`")
    fields = _names(data.get("fields"), source, f"{where}.fields")
    for i, path in enumerate(fields):
        check_float_path(type_name, path, source, f"{where}.fields[{i}]")
    return ActionSink(topic, type_name, fields, (), len(fields))


def _reward(data: Any, source: str, where: str) -> RewardSource:
    from cugro_ros.core.code_reference import check_importable_name

    _check_keys(data, REWARD_KEYS, source, where)
    if (data.get("topic") is None) == (data.get("function") is None):
        raise MappingError(f"{source}: {where}: needs exactly one of topic (with type) or function "
                           "('module:function')")
    if data.get("function") is not None:
        _refuse(data, ("type", "field"), source, where, "a reward function reads no topic")
        ref = data["function"]
        if not isinstance(ref, str) or not _REFERENCE.match(ref):
            raise MappingError(f"{source}: {where}.function: must be 'module:function', got {ref!r}")
        check_importable_name(ref, f"{source}: {where}", "function", MappingError)
        return RewardSource(function=ref)
    topic = _topic(data, source, where)
    type_name = _type(data, REWARD_TYPES, "a reward", source, where)
    field = data.get("field", "data")
    if not isinstance(field, str):
        raise MappingError(f"{source}: {where}.field: must be a field name, got {field!r}")
    check_float_path(type_name, field, source, f"{where}.field")
    return RewardSource(topic, type_name, field)


def _episode_end(data: Any, source: str, where: str) -> EpisodeEndSource:
    _check_keys(data, EPISODE_END_KEYS, source, where)
    topic = _topic(data, source, where)
    type_name = _type({"type": BOOL, **data}, EPISODE_END_TYPES, "an episode end", source, where)
    kind = data.get("kind", "truncated")
    if kind not in EPISODE_END_KINDS:
        raise MappingError(f"{source}: {where}.kind: must be one of {list(EPISODE_END_KINDS)}, got {kind!r}")
    return EpisodeEndSource(topic, type_name, kind)


def _check_topics(sources: Iterable[ObservationSource], action: ActionSink, reward: RewardSource | None,
                  end: EpisodeEndSource | None, source: str) -> None:
    """One type per topic; observation sources may share a topic, nothing else may (a step's action must
    not be part of its own observation, a reward must not be an input)."""
    seen: dict[str, tuple[str, str]] = {}
    roles = [(f"observation[{i}]", s.topic, s.type) for i, s in enumerate(sources)]
    roles.append(("action", action.topic, action.type))
    if reward is not None and reward.topic:
        roles.append(("reward", reward.topic, reward.type))
    if end is not None:
        roles.append(("episode_end", end.topic, end.type))
    for where, topic, type_name in roles:
        if topic in seen:
            other, other_type = seen[topic]
            if other_type != type_name:
                raise MappingError(f"{source}: {where}.topic: {topic} is mapped as {type_name} here and as "
                                   f"{other_type} in {other}; a topic has one type")
            if not (where.startswith("observation") and other.startswith("observation")):
                raise MappingError(f"{source}: {where}.topic: {topic} is already {other}; only observation "
                                   "sources may share a topic")
            continue
        seen[topic] = (where, type_name)


# ---- message definitions (rosbags' Jazzy typestore) -----------------------------------------------------


@functools.lru_cache(maxsize=1)
def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def check_float_path(type_name: str, path: str, source: str, key: str) -> None:
    """Refuse a dotted field path that does not exist in `type_name` or does not end at a float64/float32."""
    from rosbags.interfaces import Nodetype

    defs = _typestore().fielddefs
    current = type_name
    parts = path.split(".")
    for i, part in enumerate(parts):
        fields = dict(defs[current][1])
        if part not in fields:
            raise MappingError(f"{source}: {key}: {current} has no field '{part}' (in '{path}'); its fields: "
                               f"{', '.join(fields)}" + _did_you_mean(part, fields))
        nodetype, spec = fields[part]
        done = ".".join(parts[:i + 1])
        last = i == len(parts) - 1
        if nodetype == Nodetype.NAME:
            if last:
                raise MappingError(f"{source}: {key}: '{done}' is {spec} in {type_name}, not a float; name one "
                                   f"of its fields ({', '.join(f'{done}.{n}' for n, _ in defs[spec][1])})")
            current = spec
        elif nodetype == Nodetype.BASE:
            if not last:
                raise MappingError(f"{source}: {key}: '{done}' is {spec[0]} in {type_name}; it has no field "
                                   f"'{parts[i + 1]}'")
            if spec[0] not in ("float64", "float32"):
                raise MappingError(f"{source}: {key}: '{path}' is {spec[0]} in {type_name}, not a float")
        else:
            raise MappingError(f"{source}: {key}: '{done}' is an array in {type_name}, not a float")


# ---- small checks ---------------------------------------------------------------------------------------


def _did_you_mean(name: str, known: Iterable[str]) -> str:
    near = difflib.get_close_matches(name, sorted(known), n=1, cutoff=0.6)
    return f"; did you mean '{near[0]}'?" if near else ""


def _check_keys(data: Any, allowed: tuple[str, ...], source: str, where: str) -> None:
    if not isinstance(data, dict):
        raise MappingError(f"{source}: {where or 'the mapping'}: must be a mapping, got {type(data).__name__}")
    for key in data:
        if key not in allowed:
            name = f"{where}.{key}" if where else str(key)
            raise MappingError(f"{source}: {name}: unknown key" + _did_you_mean(str(key), allowed)
                               + f" (known: {', '.join(allowed)})")


def _refuse(data: dict, keys: tuple[str, ...], source: str, where: str, why: str) -> None:
    for key in keys:
        if data.get(key) is not None:
            raise MappingError(f"{source}: {where}.{key}: not used here ({why})")


def _topic(data: dict, source: str, where: str) -> str:
    topic = data.get("topic")
    if not isinstance(topic, str) or not _TOPIC.match(topic):
        raise MappingError(f"{source}: {where}.topic: must be a ROS topic name (e.g. /joint_states), got {topic!r}")
    return topic


def _type(data: dict, supported: tuple[str, ...], what: str, source: str, where: str) -> str:
    name = data.get("type")
    if name in supported:
        return name
    if not isinstance(name, str):
        raise MappingError(f"{source}: {where}.type: required, one of {', '.join(supported)}")
    known = "" if name in _typestore().fielddefs else " (no ROS 2 Jazzy message type of that name)"
    raise MappingError(f"{source}: {where}.type: {name} is not supported for {what}{known}; supported: "
                       f"{', '.join(supported)}" + _did_you_mean(name, supported))


def _names(value: Any, source: str, key: str) -> tuple[str, ...]:
    if not isinstance(value, list) or not value or not all(isinstance(v, str) and v for v in value):
        raise MappingError(f"{source}: {key}: must be a non-empty list of names, got {value!r}")
    if len(set(value)) != len(value):
        raise MappingError(f"{source}: {key}: names a field or joint twice: {value}")
    return tuple(value)


def _count(value: Any, source: str, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= MAX_SIZE:
        raise MappingError(f"{source}: {key}: must be a whole number in [1, {MAX_SIZE}], got {value!r}")
    return value


def _indices(value: Any, source: str, key: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not value or any(
            isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < MAX_SIZE for v in value):
        raise MappingError(f"{source}: {key}: must be a non-empty list of entry numbers >= 0, got {value!r}")
    return tuple(value)


def _seconds(value: Any, source: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value < float("inf"):
        raise MappingError(f"{source}: {key}: must be a number of seconds > 0, got {value!r}")
    return float(value)
