"""The live observation: every source's newest good message, concatenated in the mapping's order.

`update(topic, msg, stamp_s)` keeps a source's newest message (a bad one raises FieldError and the
previous good one stays); `observation(now_s)` refuses with StaleObservation when a source was never seen
('missing') or its newest message is older than max_age_s ('stale'). A policy node acts only on what
`observation` returns. Times are seconds on one clock: `stamp_s` is the receipt time (live: the node's
clock when the message arrived; a bag: its log time); with `time: header` a message whose type has a
header is timed by header.stamp instead, which is then compared with `now_s` (both clocks must agree).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cugro_ros.core.bridge.fields import FieldError, extract, header_stamp_s
from cugro_ros.core.bridge.mapping import HEADER_TYPES, IOMapping


class StaleObservation(Exception):
    """No observation now: `reason` is 'missing' (a source never seen) or 'stale' (older than the limit);
    `topics` names the sources."""

    def __init__(self, message: str, reason: str, topics: tuple[str, ...]):
        super().__init__(message)
        self.reason = reason
        self.topics = topics


def message_time(time_rule: str, type_name: str, msg: Any, stamp_s: float, topic: str) -> float:
    """The time a message counts at under the mapping's `time` rule."""
    if time_rule != "header" or type_name not in HEADER_TYPES:
        return float(stamp_s)
    stamp = header_stamp_s(msg)
    if not stamp:   # an unstamped header (0) would look older than anything: the publisher did not stamp it
        raise FieldError(f"{topic}: header.stamp is zero; `time: header` needs stamped messages")
    return stamp


class ObservationAssembler:
    """The newest message of every observation source; `max_age_s` defaults to the mapping's."""

    def __init__(self, mapping: IOMapping, max_age_s: float | None = None):
        self.mapping = mapping
        self.max_age_s = mapping.max_age_s if max_age_s is None else float(max_age_s)
        self._sources = mapping.observation
        self._by_topic: dict[str, list[int]] = {}
        for i, source in enumerate(self._sources):
            self._by_topic.setdefault(source.topic, []).append(i)
        self._values: list[np.ndarray | None] = [None] * len(self._sources)
        self._stamps = np.full(len(self._sources), np.nan)
        self.counts = {"accepted": 0, "bad": 0, "observations": 0, "missing": 0, "stale": 0}

    @property
    def topics(self) -> list[str]:
        return list(self._by_topic)

    def update(self, topic: str, msg: Any, stamp_s: float) -> None:
        """Take a message of an observation topic (all of a topic's sources, or none if one is bad)."""
        indices = self._by_topic.get(topic)
        if indices is None:
            raise KeyError(f"{topic} is not an observation topic of {self.mapping.source}")
        try:
            t = message_time(self.mapping.time, self._sources[indices[0]].type, msg, stamp_s, topic)
            values = [extract(self._sources[i], msg) for i in indices]
        except FieldError:
            self.counts["bad"] += 1
            raise
        for i, v in zip(indices, values, strict=True):
            self._values[i] = v
            self._stamps[i] = t
        self.counts["accepted"] += 1

    def observation(self, now_s: float) -> np.ndarray:
        """The observation at `now_s`, or StaleObservation."""
        missing = [s.topic for s, v in zip(self._sources, self._values, strict=True) if v is None]
        if missing:
            self.counts["missing"] += 1
            topics = tuple(dict.fromkeys(missing))
            raise StaleObservation(f"no message yet on {', '.join(topics)}", "missing", topics)
        ages = now_s - self._stamps
        old = np.flatnonzero(ages > self.max_age_s)
        if len(old):
            self.counts["stale"] += 1
            topics = tuple(dict.fromkeys(self._sources[i].topic for i in old))
            worst = float(ages[old].max())
            raise StaleObservation(f"{', '.join(topics)}: newest message {worst:.3g} s old, older than "
                                   f"{self.max_age_s:g} s", "stale", topics)
        self.counts["observations"] += 1
        return np.concatenate(self._values)

    def clear(self) -> None:
        """Forget every message (e.g. after a reset of the robot)."""
        self._values = [None] * len(self._sources)
        self._stamps[:] = np.nan
