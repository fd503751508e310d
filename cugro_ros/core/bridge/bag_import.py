"""A bag of a robot's standard topics -> one suite dataset file (`cugro dataset import`).

The bag is a rosbag2 directory or a bare .mcap file (as `ros2 bag record -s mcap` writes it), read with
rosbags' AnyReader and its own message definitions; messages go to TransitionAssembler in log-time
order (the alignment rule: transitions.py, docs/mapping.md) and the transitions to `write_dataset`, the
format the recorder writes, so the learner reads the file like any other.

Returns recorded with the data: behavior_return is the mean return of the imported episodes (what the
robot's behaviour scored in this data; an episode cut at a gap or a dropped step counts as it is), and
random_return is unknown (NaN: normalised scores then read n/a) unless the caller knows it. The file's
log times are write_dataset's (1 ms apart from the first step's time), not the bag's.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from cugro_ros.core.bridge.mapping import IOMapping
from cugro_ros.core.bridge.transitions import TransitionAssembler


class BagImportError(ValueError):
    """A bag that cannot be imported with this mapping and task; the message names the bag."""


def import_bag(bag: str | os.PathLike, mapping: IOMapping, spec, out: str | os.PathLike, *,
               behavior_return: float | None = None, random_return: float | None = None, overwrite: bool = False,
               reorder_s: float | None = None) -> dict[str, Any]:
    """Read `bag`, assemble its transitions with `mapping`, write them as `spec`'s dataset at `out`.

    `spec`: a TaskSpec whose observation/action dims equal the mapping's (a robot family's declared
    sizes). Returns the report: the assembler's counts, the output path, the returns and how many
    actions lie outside the task's action bounds.
    """
    from cugro_ros.core.bridge.recording import check_fits
    from cugro_ros.core.data.dataset import Dataset
    from cugro_ros.core.data.mcap_io import write_dataset
    from cugro_ros.core.tasks import action_bounds

    bag = Path(bag)
    if not overwrite and os.path.exists(out):
        raise BagImportError(f"{out}: the output file exists (--force / overwrite=True replaces it)")
    check_fits(mapping, spec)
    assembler = TransitionAssembler(mapping, reorder_s=reorder_s)
    first_ns = _read(bag, mapping, assembler)
    counts = assembler.finish()
    rows = assembler.transitions
    if not rows:
        dropped = ", ".join(f"{k} {v}" for k, v in counts["dropped"].items() if v) or "none"
        raise BagImportError(f"{bag}: no transition could be assembled from {counts['steps']} action messages "
                             f"(dropped: {dropped}; bad messages: {_nonzero(counts['bad_messages']) or 'none'})")
    actions = np.array([t.action for t in rows], dtype=np.float64)
    rewards = np.array([t.reward for t in rows], dtype=np.float64)
    episode = np.array([t.episode for t in rows], dtype=np.int64)
    low, high = (np.asarray(b, dtype=np.float64) for b in action_bounds(spec))
    outside = int(np.sum(np.any((actions < low) | (actions > high), axis=1)))
    mean_return = float(np.mean(np.bincount(episode, weights=rewards)))
    behavior = mean_return if behavior_return is None else float(behavior_return)
    random = math.nan if random_return is None else float(random_return)
    report = {"bag": str(bag), "out": str(out), "mapping": mapping.source, **counts, "behavior_return": behavior,
              "random_return": random, "mean_episode_return": mean_return, "actions_outside_bounds": outside,
              "max_gap_s": mapping.max_gap_s, "tolerance_s": mapping.tolerance_s, "time": mapping.time}
    dataset = Dataset(
        spec=spec, obs=np.array([t.obs for t in rows], dtype=np.float64), actions=actions, rewards=rewards,
        next_obs=np.array([t.next_obs for t in rows], dtype=np.float64),
        terminated=np.array([t.terminated for t in rows], dtype=bool),
        truncated=np.array([t.truncated for t in rows], dtype=bool), episode=episode,
        step=np.array([t.step for t in rows], dtype=np.int64), behavior_return=behavior, random_return=random,
        metadata={"imported_from": str(bag), "import": report})
    report["out"] = str(write_dataset(out, dataset, start_time_ns=first_ns, overwrite=overwrite))
    return report


def _read(bag: Path, mapping: IOMapping, assembler: TransitionAssembler) -> int:
    """Feed every message of the mapped topics; returns the first action's log time (ns)."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.rosbag2 import ReaderError
    from rosbags.serde import SerdeError
    from rosbags.typesys import TypesysError

    if not bag.exists():
        raise BagImportError(f"{bag}: no such bag (a rosbag2 directory or an .mcap file)")
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise BagImportError(f"{bag}: not a rosbag2 bag directory (no metadata.yaml)")
    action_topic = _bag_topic(mapping.action.topic)
    first_ns = None
    try:
        with AnyReader([bag]) as reader:
            connections = _connections(reader, mapping, bag)
            chosen = [c for c in reader.connections if c.id in connections]
            for connection, timestamp, raw in reader.messages(connections=chosen):
                msg = reader.deserialize(raw, connection.msgtype)
                if first_ns is None and connection.topic == action_topic:
                    first_ns = timestamp
                assembler.feed(connections[connection.id], msg, timestamp / 1e9)
    except (AnyReaderError, ReaderError, SerdeError, TypesysError, OSError) as exc:
        raise BagImportError(f"{bag}: cannot read the bag: {' '.join(str(exc).split()) or type(exc).__name__}") \
            from None
    return 0 if first_ns is None else int(first_ns)


def _connections(reader, mapping: IOMapping, bag: Path) -> dict[int, str]:
    """The id of the bag's every connection of a mapped topic -> the mapping's topic name; refuses a topic the
    bag lacks or records with another type."""
    wanted: dict[int, str] = {}
    for topic, type_name in mapping.topics():
        found = [c for c in reader.connections if c.topic == _bag_topic(topic)]
        if not found:
            have = ", ".join(sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})) or "none"
            raise BagImportError(f"{bag}: no topic {_bag_topic(topic)} ({type_name}) in the bag; it has: {have}")
        for c in found:
            if c.msgtype != type_name:
                raise BagImportError(f"{bag}: topic {c.topic} is {c.msgtype} in the bag; {mapping.source} maps it "
                                     f"as {type_name}")
            wanted[c.id] = topic
    return wanted


def _bag_topic(topic: str) -> str:
    """A bag records fully qualified names: a relative mapping topic is taken in the root namespace."""
    return topic if topic.startswith("/") else "/" + topic


def _nonzero(per_topic: dict[str, int]) -> str:
    return ", ".join(f"{topic} {n}" for topic, n in per_topic.items() if n)
