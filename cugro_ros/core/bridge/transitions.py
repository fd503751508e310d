"""Transitions from a time-ordered stream of a robot's messages: the alignment rule (docs/mapping.md).

Each message counts at its time (seconds, one clock): the receipt time the caller passes (live: arrival;
a bag: the log time), or header.stamp under `time: header` for a type that has a header.

- A **step** is each message on the action topic, at its time t.
- Its **observation**: every source's newest message at or before t, none older than tolerance_s
  (else the step is dropped: `observation_missing`, `observation_stale`).
- Its **reward**: the first reward message after the action, t < t_r <= t + tolerance_s (else
  `reward_missing`); one reward message serves every step whose window it falls in. With
  `reward.function`, fn(obs, action, next_obs); a non-finite result drops the step (`reward_invalid`).
- Its **next_obs**: the next step's observation. If the next action comes more than max_gap_s later,
  the step is dropped (`gap`, and one gap is counted); if the next step has no observation, it is
  dropped too (`next_observation`). The data's last step has no next step (`end_of_data`).
- An **episode end** (Bool true) at t_e ends the episode at the latest step (at most max_gap_s before
  it): that step is `truncated` or `terminated` (episode_end.kind), its next_obs the observation at t_e
  by the same rule (else
  `next_observation`). An end with no step to end (a repeated end, or one long after the last step)
  is counted in `episode_ends_unattached`.
- A dropped step ends the episode: the transition before it is `truncated`, the next kept one starts a
  new episode, so no transition spans a gap or a dropped step. The data's last transition is truncated.
- A message that does not give the mapped values (FieldError: a missing joint, a wrong length, NaN) is
  counted per topic in `bad_messages`: an observation source keeps its previous good message (which
  ages), a bad action drops its step (`bad_action`), a bad reward message is skipped.
- A command followed by another before any new state (a message of the first observation source) or
  reward is `superseded`: a forward controller applies the newest command, so the robot never carried
  it out (a controller that answered one state twice; its answer to an episode's final state when the
  reset state follows at once). It is dropped and counted, and cuts no episode.

A step with several reasons counts under the first in DROP_REASONS. Messages must be fed in time order;
under `time: header` each is held `reorder_s` of receipt time (default tolerance_s) and put back in
header order, and one later than that is counted in `late_messages` and skipped.
"""

from __future__ import annotations

import heapq
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cugro_ros.core.bridge.assembler import ObservationAssembler, StaleObservation, message_time
from cugro_ros.core.bridge.fields import FieldError, extract
from cugro_ros.core.bridge.mapping import IOMapping, MappingError, ObservationSource
from cugro_ros.core.bridge.reward import call_reward, load_reward_function
from cugro_ros.core.finite import FLOAT32_MAX

END_REQUEST = "<end_episode>"    # the pseudo-topic of an episode end asked for by a call (end_episode)
DROP_REASONS = ("bad_action", "observation_missing", "observation_stale", "reward_missing", "reward_invalid",
                "next_observation", "gap", "end_of_data")
SUPERSEDED = "superseded"   # counted under `dropped` too, but it cuts no episode


@dataclass(frozen=True)
class Transition:
    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    episode: int
    step: int
    time_s: float      # the action's time


@dataclass(eq=False)
class _Step:
    time_s: float
    action: np.ndarray | None = None
    obs: np.ndarray | None = None
    reasons: set[str] = field(default_factory=set)
    reward: float = math.nan
    reward_done: bool = False     # the reward is known, or its window has closed
    next_obs: np.ndarray | None = None
    next_done: bool = False       # the next observation is known, or known to be unavailable
    terminal: bool = False

    @property
    def reason(self) -> str:
        return next((r for r in DROP_REASONS if r in self.reasons), "")


class TransitionAssembler:
    """Feed messages in time order (`feed`), then `finish()`; each transition goes to `on_transition`,
    or into `transitions` when there is no callback. `counts` says what was read, kept and dropped."""

    def __init__(self, mapping: IOMapping, on_transition: Callable[[Transition], None] | None = None, *,
                 reorder_s: float | None = None):
        if mapping.reward is None:
            raise MappingError(f"{mapping.source}: reward: required to assemble transitions (a recording or an "
                               "import)")
        self.mapping = mapping
        self.on_transition = on_transition
        self.transitions: list[Transition] = []
        self.reorder_s = (mapping.tolerance_s if mapping.time == "header" else 0.0) if reorder_s is None \
            else float(reorder_s)
        self._types = dict(mapping.topics())
        self._obs = ObservationAssembler(mapping, max_age_s=mapping.tolerance_s)
        self._obs_topics = set(self._obs.topics)
        self._state_topic = mapping.observation[0].topic   # its messages are the robot's state updates
        self._last_news = -math.inf      # the time of the last state update or reward message
        self._action = mapping.action.as_source()
        reward = mapping.reward
        self._reward = ObservationSource(reward.topic, reward.type, (reward.field,), size=1) if reward.topic else None
        self._reward_fn = load_reward_function(mapping) if reward.function else None
        self._end_topic = mapping.episode_end.topic if mapping.episode_end is not None else None
        self._heap: list[tuple[float, int, str, Any]] = []
        self._order = 0
        self._clock = -math.inf          # the time of the last message processed
        self._open: deque[_Step] = deque()
        self._last: _Step | None = None  # the latest step: the one the next action or episode end completes
        self._held: _Step | None = None  # a kept step waiting to learn whether the episode goes on after it
        self._episode = 0
        self._step = 0
        self._finished = False
        self.last_error = ""
        topics = list(self._types)
        self.counts: dict[str, Any] = {
            "messages": dict.fromkeys(topics, 0), "bad_messages": dict.fromkeys(topics, 0),
            "late_messages": dict.fromkeys(topics, 0), "steps": 0, "transitions": 0, "episodes": 0,
            "dropped": dict.fromkeys((*DROP_REASONS, SUPERSEDED), 0), "gaps": 0, "episode_ends": 0,
            "episode_ends_unattached": 0,
        }

    # ---- input ----------------------------------------------------------------------------------------

    def feed(self, topic: str, msg: Any, stamp_s: float) -> None:
        """One message of a mapped topic, received at `stamp_s` (seconds)."""
        if self._finished:
            raise RuntimeError("TransitionAssembler.feed after finish()")
        type_name = self._types.get(topic)
        if type_name is None:
            raise KeyError(f"{topic} is not a topic of {self.mapping.source}")
        self.counts["messages"][topic] += 1
        try:
            t = message_time(self.mapping.time, type_name, msg, stamp_s, topic)
        except FieldError as exc:
            self._bad(topic, exc)
            return
        if t < self._clock:
            self.counts["late_messages"][topic] += 1
            return
        heapq.heappush(self._heap, (t, self._order, topic, msg))
        self._order += 1
        self._release(float(stamp_s) - self.reorder_s)

    def end_episode(self, stamp_s: float) -> None:
        """An episode end at `stamp_s` that comes as a call, not a message (the robot_recorder's ~/end_episode
        service): the same rule as an episode-end message at that time."""
        if self._finished:
            raise RuntimeError("TransitionAssembler.end_episode after finish()")
        heapq.heappush(self._heap, (float(stamp_s), self._order, END_REQUEST, None))
        self._order += 1
        self._release(float(stamp_s) - self.reorder_s)

    def finish(self) -> dict[str, Any]:
        """Process what is held, close the open steps and the last episode; returns `counts`."""
        if not self._finished:
            self._release(math.inf)
            for step in self._open:
                if not step.reward_done:
                    step.reasons.add("reward_missing")
                    step.reward_done = True
            if self._last is not None and not self._last.next_done:
                self._last.reasons.add("end_of_data")
                self._last.next_done = True
            self._resolve()
            self._end_episode()
            self._finished = True
        return self.counts

    # ---- processing, in time order --------------------------------------------------------------------

    def _release(self, horizon: float) -> None:
        while self._heap and self._heap[0][0] <= horizon:
            t, _, topic, msg = heapq.heappop(self._heap)
            self._process(topic, msg, t)

    def _process(self, topic: str, msg: Any, t: float) -> None:
        self._clock = t
        self._expire_rewards(t)
        if topic == self._state_topic or (self._reward is not None and topic == self._reward.topic):
            self._last_news = t
        if topic in self._obs_topics:
            try:
                self._obs.update(topic, msg, t)
            except FieldError as exc:
                self._bad(topic, exc)
        elif topic == self._action.topic:
            self._on_action(msg, t)
        elif self._reward is not None and topic == self._reward.topic:
            self._on_reward(msg, t)
        elif topic == END_REQUEST or (topic == self._end_topic and bool(msg.data)):
            self._on_episode_end(t)
        self._resolve()

    def _on_action(self, msg: Any, t: float) -> None:
        self.counts["steps"] += 1
        prev = self._last
        if prev is not None and not prev.next_done and self._last_news <= prev.time_s:
            # A command the robot never carried out: a newer one came before its next state or reward, and a
            # forward controller applies the newest (a controller answering the same state twice, a reset).
            self._open.remove(prev)
            self._last = None
            self.counts["dropped"][SUPERSEDED] += 1
        step = _Step(t, reward_done=self._reward_fn is not None)
        try:
            step.action = extract(self._action, msg)
        except FieldError as exc:
            self._bad(self._action.topic, exc)
            step.reasons.add("bad_action")
        try:
            step.obs = self._obs.observation(t)
        except StaleObservation as exc:
            step.reasons.add(f"observation_{exc.reason}")
        prev = self._last
        if prev is not None and not prev.next_done:
            if t - prev.time_s > self.mapping.max_gap_s:
                prev.reasons.add("gap")
                self.counts["gaps"] += 1
            elif step.obs is None:
                prev.reasons.add("next_observation")
            else:
                prev.next_obs = step.obs
            prev.next_done = True
        self._last = step
        self._open.append(step)

    def _on_reward(self, msg: Any, t: float) -> None:
        try:
            value = float(extract(self._reward, msg)[0])
        except FieldError as exc:
            self._bad(self._reward.topic, exc)
            return
        for step in self._open:
            if not step.reward_done and step.time_s < t <= step.time_s + self.mapping.tolerance_s:
                step.reward = value
                step.reward_done = True

    def _expire_rewards(self, t: float) -> None:
        for step in self._open:
            if not step.reward_done and t > step.time_s + self.mapping.tolerance_s:
                step.reasons.add("reward_missing")
                step.reward_done = True

    def _on_episode_end(self, t: float) -> None:
        last = self._last
        if last is None or last.next_done or t - last.time_s > self.mapping.max_gap_s:
            self.counts["episode_ends_unattached"] += 1
            return
        self.counts["episode_ends"] += 1
        last.terminal = last.next_done = True
        try:
            last.next_obs = self._obs.observation(t)
        except StaleObservation:
            last.reasons.add("next_observation")

    def _resolve(self) -> None:
        """Settle the oldest steps whose reward and next observation are known, in order."""
        while self._open and self._open[0].reward_done and self._open[0].next_done:
            step = self._open.popleft()
            if not step.reasons and self._reward_fn is not None:
                step.reward = call_reward(self._reward_fn, self.mapping.reward.function, step.obs, step.action,
                                          step.next_obs)
                if not (math.isfinite(step.reward) and abs(step.reward) <= FLOAT32_MAX):
                    step.reasons.add("reward_invalid")
            if step.reasons:
                self.counts["dropped"][step.reason] += 1
                self._end_episode()
                continue
            if self._held is not None:
                self._emit(self._held, terminated=False, truncated=False)
            self._held = None
            if step.terminal:
                end = self.mapping.episode_end
                terminated = end is not None and end.kind == "terminated"     # a call without the key: truncated
                self._emit(step, terminated=terminated, truncated=not terminated)
            else:
                self._held = step

    def _end_episode(self) -> None:
        if self._held is not None:
            self._emit(self._held, terminated=False, truncated=True)
            self._held = None

    def _emit(self, step: _Step, *, terminated: bool, truncated: bool) -> None:
        transition = Transition(step.obs, step.action, step.reward, step.next_obs, terminated, truncated,
                                self._episode, self._step, step.time_s)
        self._step += 1
        self.counts["transitions"] += 1
        if terminated or truncated:
            self._episode += 1
            self._step = 0
            self.counts["episodes"] += 1
        if self.on_transition is None:
            self.transitions.append(transition)
        else:
            self.on_transition(transition)

    def _bad(self, topic: str, exc: FieldError) -> None:
        self.counts["bad_messages"][topic] += 1
        self.last_error = str(exc)
