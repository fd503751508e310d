"""What the learner keeps per task (`TaskRecord`), the normalisation frame of its policy models
(`PolicyFrame`), the progress of a task in training (`TaskProgress`, what a phase checkpoint holds),
and the seeds and fingerprints that make runs repeatable and resumable."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cugro_ros.core.cugro.returns import ReturnStats
from cugro_ros.core.data import Dataset
from cugro_ros.core.normalize import MinMaxNormalizer
from cugro_ros.core.tasks import TaskSpec


def phase_seed(seed: int, position: int, phase: str) -> int:
    digest = hashlib.sha256(f"cugro/{seed}/{position}/{phase}".encode()).digest()
    return int.from_bytes(digest[:8], "little") & ((1 << 63) - 1)


def dataset_fingerprint(dataset: Dataset) -> str:
    h = hashlib.sha256(dataset.spec.to_json().encode())
    for name in ("obs", "actions", "rewards", "terminated", "truncated", "episode"):
        h.update(np.ascontiguousarray(getattr(dataset, name)).tobytes())
    return h.hexdigest()[:16]


def union_normalizer(normalizers: Sequence[MinMaxNormalizer]) -> MinMaxNormalizer:
    """The min-max normaliser over the union of the given boxes."""
    low = np.min(np.stack([n.low for n in normalizers]), axis=0)
    high = np.max(np.stack([n.high for n in normalizers]), axis=0)
    return MinMaxNormalizer(low, high)


# --------------------------------------------------------------------------------------------
# What the learner keeps per task, and the normalisation frames


@dataclass
class TaskRecord:
    spec: TaskSpec
    state_norm: MinMaxNormalizer
    action_norm: MinMaxNormalizer
    returns: ReturnStats
    num_transitions: int
    fingerprint: str
    behavior_return: float
    random_return: float
    action_low: list[float]
    action_high: list[float]

    def to_dict(self) -> dict[str, Any]:
        return {"spec": self.spec.to_dict(), "state_normalizer": self.state_norm.to_dict(),
                "action_normalizer": self.action_norm.to_dict(), "return_stats": self.returns.to_dict(),
                "num_transitions": self.num_transitions, "fingerprint": self.fingerprint,
                "behavior_return": self.behavior_return, "random_return": self.random_return,
                "action_low": self.action_low, "action_high": self.action_high}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TaskRecord:
        return cls(TaskSpec.from_dict(d["spec"]), MinMaxNormalizer.from_dict(d["state_normalizer"]),
                   MinMaxNormalizer.from_dict(d["action_normalizer"]), ReturnStats.from_dict(d["return_stats"]),
                   int(d["num_transitions"]), str(d["fingerprint"]), float(d["behavior_return"]),
                   float(d["random_return"]), list(d["action_low"]), list(d["action_high"]))


@dataclass
class PolicyFrame:
    """How states/actions are normalised for the behavior model and the critic."""

    mode: str                                   # "global" | "task"
    records: list[TaskRecord]
    global_state: MinMaxNormalizer | None = None
    global_action: MinMaxNormalizer | None = None

    def state_norm(self, task: int) -> MinMaxNormalizer:
        return self.global_state if self.mode == "global" else self.records[task].state_norm

    def action_norm(self, task: int) -> MinMaxNormalizer:
        return self.global_action if self.mode == "global" else self.records[task].action_norm

    def refit(self) -> None:
        """Global bounds = union of every registered task's bounds (they only grow)."""
        self.global_state = union_normalizer([r.state_norm for r in self.records])
        self.global_action = union_normalizer([r.action_norm for r in self.records])

    def normalize(self, states: np.ndarray, actions: np.ndarray, tasks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row-wise normalisation; `tasks[i]` picks the normaliser in the per-task frame."""
        s, a = np.empty_like(states, dtype=np.float64), np.empty_like(actions, dtype=np.float64)
        for k in np.unique(tasks):
            rows = tasks == k
            s[rows] = self.state_norm(int(k)).normalize(states[rows])
            a[rows] = self.action_norm(int(k)).normalize(actions[rows])
        return s, a

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode,
                "global_state": self.global_state.to_dict() if self.global_state else None,
                "global_action": self.global_action.to_dict() if self.global_action else None}

    @classmethod
    def from_dict(cls, d: dict[str, Any], records: list[TaskRecord]) -> PolicyFrame:
        return cls(d["mode"], records,
                   MinMaxNormalizer.from_dict(d["global_state"]) if d.get("global_state") else None,
                   MinMaxNormalizer.from_dict(d["global_action"]) if d.get("global_action") else None)


@dataclass
class TaskProgress:
    """A task in progress: which phases are done, the pseudo data, timings."""

    position: int
    phases_done: list[str] = field(default_factory=list)
    replay: dict[str, np.ndarray] = field(default_factory=dict)
    old_frame: dict[str, Any] | None = None
    phases: dict[str, dict[str, Any]] = field(default_factory=dict)   # per-phase stats (seconds, rates, memory)

    @property
    def complete(self) -> bool:
        return "critic" in self.phases_done

    def to_dict(self) -> dict[str, Any]:
        return {"position": self.position, "phases_done": list(self.phases_done), "old_frame": self.old_frame,
                "phases": self.phases}

    @classmethod
    def from_dict(cls, d: dict[str, Any], replay: dict[str, np.ndarray] | None) -> TaskProgress:
        return cls(int(d["position"]), list(d["phases_done"]), dict(replay or {}), d.get("old_frame"),
                   dict(d.get("phases", {})))
