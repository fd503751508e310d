"""The simulator node's stepping, ROS-free: the current task's `TaskSimulator`, its phase after a (re)start,
the action held (realtime) or pending (lockstep, paused), the observation's resend bookkeeping and the
counters `/diagnostics` reports. ros/nodes/simulator.py turns messages into these calls and publishes
what they return; docs/interfaces.md describes the behaviour.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from cugro_ros.core.simulation import ACTION_REJECT_REASONS, ActionError, SimulationDiverged, TaskSimulator
from cugro_ros.core.tasks import TaskSpec

TASK_ACK_WAIT_S = 1.0  # at most this long after settling, wait for `task` readers to acknowledge the spec
# Lockstep: an observation still unanswered this long after a new `observation` subscriber matched is
# published again, so that a VOLATILE acting node started (or restarted) while the simulator waits gets
# it. The grace lets a TRANSIENT_LOCAL late joiner answer its latched replay first (no duplicate).
RESEND_GRACE_S = 0.5
STALL_WARN_S = 1.0  # lockstep: /diagnostics WARN once an observation waits longer than this
SETTLING, STARTING, RUNNING = "settling", "starting", "running"


@dataclass
class Step:
    """What one env step gives the node to publish."""

    vector: np.ndarray                    # the transition, packed (core/transition.py)
    episode: tuple[int, float, int] | None  # (episode, return, length) when the step ended an episode


class SimulatorLoop:
    def __init__(self, now: float) -> None:
        self.sim: TaskSimulator | None = None
        self.phase = STARTING
        self.paused = False
        # Lifetime counters (never reset); the per-task ones are reset by `begin`.
        self.total_steps = self.total_episodes = self.tasks_started = 0
        self.rejected: Counter[str] = Counter({r: 0 for r in ACTION_REJECT_REASONS})
        self.clipped = self.missed = self.stale = self.diverged = self.resent = 0
        self.sim_time_ns = 0
        self.obs_matches = 0           # observation subscribers matched so far (DDS total_count)
        self.matches_at_publish = 0    # ... when the observation now waiting was (re)published
        self.last_match_time = 0.0
        self._diag_last = (now, 0, 0, 0)  # time, total steps, rejections, missed

    # Task lifecycle

    def begin(self, spec: TaskSpec, seed: int, clip_actions: bool, settle_s: float, now: float) -> TaskSimulator:
        """(Re)start `spec`: a new env, the per-task state reset, settling for `settle_s` first."""
        if self.sim is not None:
            self.sim.close()
        self.sim = TaskSimulator(spec, seed=seed, clip_actions=clip_actions)
        self.dt_ns = int(round(self.sim.dt * 1e9))
        self.task_steps = self.task_episodes = 0
        self.last_return = float("nan")
        self.held = np.zeros(self.sim.layout.act_dim)  # realtime: zero-order hold, zeros before the first action
        self.fresh = False
        self.pending: np.ndarray | None = None  # lockstep: an action that arrived while paused
        self.last_obs_time = now
        self.tasks_started += 1
        self.phase = SETTLING if settle_s > 0 else STARTING
        self.settle_until = now + settle_s
        return self.sim

    def starts_now(self, now: float, lockstep: bool, subscribed: bool, acked: bool) -> bool:
        """Whether the task's first observation goes out now: settled, (lockstep) an observation subscriber
        there, every `task` reader holding the new spec (or TASK_ACK_WAIT_S given up on that)."""
        if self.phase == SETTLING:
            if now < self.settle_until:
                return False
            self.phase = STARTING
        if self.phase != STARTING:
            return False
        # Published to nobody, the first observation would be lost for a volatile subscriber and the loop
        # would never start.
        if (lockstep and not subscribed) or (not acked and now < self.settle_until + TASK_ACK_WAIT_S):
            return False
        self.phase = RUNNING
        return True

    # Actions and steps

    def take_action(self, raw: np.ndarray, lockstep: bool) -> tuple[str, np.ndarray | None]:
        """("stale" | "held" | "pending" | "step", the action to step now); ActionError (counted) rejects it."""
        if self.phase != RUNNING:
            self.stale += 1
            return "stale", None
        try:
            action = self.sim.check_action(raw)
        except ActionError as exc:
            self.rejected[exc.reason] += 1
            raise
        if self.sim.clip_actions and not np.array_equal(action, raw):
            self.clipped += 1
        if not lockstep:
            self.held, self.fresh = action, True
            return "held", None
        if self.paused:
            if self.pending is not None:
                self.stale += 1  # a second answer to one observation: the older one is dropped
            self.pending = action
            return "pending", None
        return "step", action

    def tick(self) -> np.ndarray | None:
        """Realtime: the action of this timer period (the last valid one: zero-order hold), or None while the
        task is not running or paused. A period without a fresh action counts as missed."""
        if self.phase != RUNNING or self.paused:
            return None
        if not self.fresh:
            self.missed += 1
        self.fresh = False
        return self.held

    def step(self, action: np.ndarray) -> Step:
        """One env step; SimulationDiverged (counted) when the env diverged (a new episode has begun)."""
        try:
            t = self.sim.step(action)
        except SimulationDiverged:
            self.diverged += 1
            raise
        self.total_steps += 1
        self.task_steps += 1
        episode = None
        if t.done:
            self.task_episodes += 1
            self.total_episodes += 1
            self.last_return = t.episode_return
            episode = (t.episode, t.episode_return, t.step + 1)
        self.sim_time_ns += self.dt_ns  # simulated time = steps so far x env dt, monotonic over tasks
        return Step(self.sim.pack(t), episode)

    def switch_mode(self, previous: str, mode: str) -> np.ndarray | None:
        """The action to step at once after a mode switch: realtime -> lockstep with the answer to the last
        observation already here (lockstep would stall otherwise); lockstep -> realtime holds a pending one."""
        if mode == "realtime" and previous == "lockstep" and self.pending is not None:
            self.held, self.fresh, self.pending = self.pending, True, None
        elif mode == "lockstep" and previous == "realtime" and self.fresh and self.phase == RUNNING \
                and not self.paused:
            self.fresh = False
            return self.held
        return None

    def pause(self, paused: bool) -> np.ndarray | None:
        """Pause or resume; on resume, the action that arrived while paused, to step now."""
        was, self.paused = self.paused, paused
        if was and not paused and self.pending is not None and self.phase == RUNNING:
            action, self.pending = self.pending, None
            return action
        return None

    # The waiting observation

    def published_observation(self, now: float) -> None:
        self.last_obs_time = now
        self.matches_at_publish = self.obs_matches

    def matched(self, total_count: int, now: float) -> None:
        if total_count > self.obs_matches:
            self.obs_matches, self.last_match_time = total_count, now

    def resend_due(self, now: float, lockstep: bool) -> bool:
        """Lockstep: whether the waiting observation goes out again, for a subscriber that matched after it."""
        if (not lockstep or self.phase != RUNNING or self.paused or self.pending is not None
                or self.obs_matches <= self.matches_at_publish
                or now - max(self.last_obs_time, self.last_match_time) < RESEND_GRACE_S):
            return False
        self.resent += 1
        return True

    # Diagnostics

    def report(self, now: float, mode: str, task_index: int, num_tasks: int,
               subscribers: int) -> tuple[str, int, dict[str, Any]]:
        """(message, level, values) of a /diagnostics status; rates since the previous report."""
        last_time, last_steps, last_rejected, last_missed = self._diag_last
        rejected = sum(self.rejected.values())
        rate = (self.total_steps - last_steps) / max(now - last_time, 1e-9)
        self._diag_last = (now, self.total_steps, rejected, self.missed)
        if self.paused:
            message = "paused"
        elif self.phase != RUNNING:
            message = "waiting for an observation subscriber" if self.phase == STARTING else "switching task"
        elif mode == "lockstep" and now - self.last_obs_time > STALL_WARN_S:
            message = f"waiting for an action for {now - self.last_obs_time:.0f} s"  # the acting node is gone or stuck
        else:
            message = f"running ({mode})"
        stalled = message.startswith("waiting for an action")
        level = 1 if rejected > last_rejected or self.missed > last_missed or stalled else 0
        spec = self.sim.spec
        values = {
            "mode": mode, "task": spec.describe(), "task_index": task_index, "num_tasks": num_tasks,
            "task_json": spec.to_json(), "steps": self.task_steps, "episodes": self.task_episodes,
            "last_episode_return": f"{self.last_return:.6g}", "total_steps": self.total_steps,
            "total_episodes": self.total_episodes, "steps_per_s": f"{rate:.1f}",
            "sim_time_s": f"{self.sim_time_ns / 1e9:.3f}",
            **{f"rejected_{reason}": n for reason, n in self.rejected.items()},
            "rejected_total": rejected, "clipped_actions": self.clipped, "missed_actions": self.missed,
            "stale_actions": self.stale, "paused": self.paused, "observation_subscribers": subscribers,
            "resent_observations": self.resent, "diverged_steps": self.diverged,
        }
        return message, level, values

    def close(self) -> None:
        if self.sim is not None:
            self.sim.close()
            self.sim = None
