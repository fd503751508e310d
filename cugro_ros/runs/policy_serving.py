"""The policy node's parameters and serving state, ROS-free: which checkpoint, which head, how it acts,
what is reloaded when, and what its diagnostics say. The node (ros/nodes/policy.py) subscribes,
publishes and translates.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cugro_ros.core.parameter_spec import InEffect, param
from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.tasks import TaskSpec
from cugro_ros.runs.paths import PathRefused, check_complete_checkpoint

ACTING_PARAMS = ("acting_steps", "num_candidates", "acting_candidates", "shared_candidates")


@dataclasses.dataclass(frozen=True)
class PolicyParams:
    checkpoint: str = param("", "checkpoint to serve: a task_NN/ directory or a run directory (its newest); setting "
                            "it loads it (hot reload); '' only before one is in service")
    checkpoint_roots: tuple[str, ...] = param((), "directories inside which checkpoints from announcements are "
                                              "accepted (empty at start-up: the run directory of `checkpoint`, "
                                              "which the parameter then shows)")
    follow_announcements: bool = param(True, "load every checkpoint announced on `checkpoint`")
    task_index: int = param(-1, "-1: the head comes from the task topic; >= 0: always act with this task's head "
                            "(a task the checkpoint in service has learned)", bounds=(-1, 10**6))
    seed: int = param(0, "seed of the acting draws; reseeded to seed + 7919 k at every task message (head k)",
                      bounds=(0, 2**31 - 1))
    deterministic: bool = param(False, "arg-max over the candidates instead of the softmax draw")
    acting_steps: int = param(0, "diffusion solver steps per decision (0: the checkpoint's acting.steps)",
                              bounds=(0, 10**4))
    num_candidates: int = param(0, "candidate actions per decision (0: the checkpoint's acting.num_candidates)",
                                bounds=(0, 10**5))
    acting_candidates: str = param("", "where the candidates come from: diffusion (the ODE), iqn (the one-pass "
                                   "model, if the checkpoint was trained with one_pass.enabled) or '' (the "
                                   "checkpoint's)", choices=("", "diffusion", "iqn"))
    shared_candidates: int = param(-1, "how many of the candidates come from the shared mu(a | s) "
                                   "(acting.shared_candidates, ours; needs a checkpoint trained with "
                                   "behavior.condition_dropout > 0; -1: the checkpoint's)", bounds=(-1, 10**5))
    torch_threads: int = param(1, "torch threads for acting", bounds=(0, 256), read_only=True)
    publish_decision_time: bool = param(False, "also publish each decision's time (ms, std_msgs/Float64) on "
                                        "~/decision_time, after its action (for latency measurements)",
                                        read_only=True)
    diagnostics_period_s: float = param(1.0, "seconds between /diagnostics reports", bounds=(0.01, 3600.0),
                                        read_only=True)
    io_mapping: str = param("", "a mapping file (docs/mapping.md): observations from the robot's standard topics, "
                            "actions as its standard command; empty: the observation and action topics",
                            read_only=True)


def resolve_checkpoint(path: str) -> Path:
    """A task_NN/ checkpoint, or a run directory's newest complete one; raises ConfigError."""
    from cugro_ros.core.cugro.checkpoint import CheckpointError
    from cugro_ros.runs.run_dir import latest_checkpoint

    try:
        found = latest_checkpoint(Path(path).expanduser()).resolve()
        return check_complete_checkpoint(found)
    except (CheckpointError, PathRefused) as exc:
        raise ConfigError(f"checkpoint: {exc}") from None


def acting_overrides(p: PolicyParams) -> dict[str, Any]:
    return {"steps": p.acting_steps or None, "num_candidates": p.num_candidates or None,
            "candidates": p.acting_candidates or None,
            "shared_candidates": None if p.shared_candidates < 0 else p.shared_candidates}


def manifest_mtime(path: Path) -> int:
    try:
        return (path / "manifest.json").stat().st_mtime_ns
    except OSError:
        return -1


@dataclasses.dataclass
class Served:
    """A loaded checkpoint and what the node needs to act with it."""

    policy: Any                  # CuGROPolicy
    path: Path
    mtime_ns: int
    source: str
    load_seconds: float
    loaded_ns: int = dataclasses.field(default_factory=time.time_ns)
    actions: int = 0

    @property
    def tasks(self) -> list[TaskSpec]:
        return self.policy.tasks

    def describe(self) -> dict[str, Any]:
        return {"checkpoint": str(self.path), "num_tasks": len(self.tasks), "tasks": [t.to_dict() for t in self.tasks],
                "method": self.policy.learner.method.name, "source": self.source,
                "load_seconds": round(self.load_seconds, 3), "loaded_unix_ns": self.loaded_ns,
                "acting": dataclasses.asdict(self.policy.acting)}


def load_served(path: Path, source: str, p: PolicyParams, sizes: tuple[int, int] | None = None,
                sizes_from: str = "") -> Served:
    """Load `path` to act as `p` says; `sizes`: the (observation, action) sizes it must take (a mapping's)."""
    from cugro_ros.core.cugro.policy import CuGROPolicy

    start = time.perf_counter()
    policy = CuGROPolicy.from_checkpoint(path, seed=p.seed, **acting_overrides(p))
    if sizes is not None and (policy.state_dim, policy.action_dim) != sizes:
        raise ConfigError(f"{path} takes {policy.state_dim} observation and {policy.action_dim} action values; "
                          f"{sizes_from} gives {sizes[0]} and {sizes[1]}")
    return Served(policy, path, manifest_mtime(path), source, time.perf_counter() - start)


def head_for(served: Served | None, task: TaskSpec | None, task_index: int) -> tuple[int | None, str]:
    """The critic head the current task uses, or (None, why there is none)."""
    if served is None:
        return None, "no checkpoint loaded yet"
    if task_index >= 0:
        if task_index < len(served.tasks):
            return task_index, ""
        return None, (f"task_index {task_index} is not learned by {served.path} (it knows tasks "
                      f"0..{len(served.tasks) - 1})")
    if task is None:
        return None, "no task spec received yet on 'task'"
    for k, known in enumerate(served.tasks):
        if (known.family, known.index, known.params) == (task.family, task.index, task.params):
            return k, ""
    known = ", ".join(t.describe() for t in served.tasks)
    return None, f"task {task.describe()} is not learned by {served.path} (it knows: {known})"


def load_checked(checkpoint: str, p: PolicyParams, load: Callable[[Path, str, PolicyParams], Served]) -> Served:
    """Load the `checkpoint` parameter's value; any failure is one ConfigError naming the path and why."""
    path = resolve_checkpoint(checkpoint)
    try:
        return load(path, "parameter", p)
    except Exception as exc:  # CheckpointError, unpickling/zip errors of a damaged file, shape mismatches
        raise ConfigError(f"checkpoint {path} failed to load: {type(exc).__name__}: {exc}") from None


def check_request(p: PolicyParams, changed: frozenset[str], current: Served | None,
                  load: Callable[[Path, str, PolicyParams], Served]) -> Served | InEffect | None:
    """A start-up or set request as a whole; a new checkpoint is loaded here (`load`), so that a damaged one is
    refused, and the parameter never names one not in service. Returns the newly loaded one, if any (with the
    first one's run directory put in effect as `checkpoint_roots` when none are given: the parameter shows it)."""
    if "checkpoint" in changed and not p.checkpoint and current is not None:
        raise ConfigError(f"checkpoint '' names none; {current.path} stays in service (set another checkpoint)")
    served = load_checked(p.checkpoint, p, load) if "checkpoint" in changed and p.checkpoint else None
    serving = served or current
    if serving is not None and p.task_index >= len(serving.tasks) and ({"task_index", "checkpoint"} & changed):
        raise ConfigError(f"task_index {p.task_index} is not learned by {serving.path} (it knows tasks "
                          f"0..{len(serving.tasks) - 1})")
    if serving is not None and served is None and set(changed) & set(ACTING_PARAMS):
        serving.policy.acting_config(**acting_overrides(p))   # it must be able to act so (iqn needs its model)
    if served is not None and current is None and not p.checkpoint_roots and "checkpoint_roots" not in changed:
        return InEffect({"checkpoint_roots": (str(served.path.parent),)}, served)
    return served


class Reloads:
    """Checkpoint loads beside the one in service: one at a time in a thread, the newest request queued, held
    on request (`hold`). The node polls `take()` on its executor, so a swap falls between two decisions."""

    def __init__(self, load: Callable[[Path, str], Served]):
        self._load = load
        self.held = False
        self._held_request: tuple[Path, str] | None = None
        self._loading: tuple[Path, str] | None = None
        self._queued: tuple[Path, str] | None = None
        self._loaded: tuple[Path, str, Served | None, str] | None = None

    def request(self, path: Path, source: str, serving: Served | None) -> str:
        """'' when a load started; else why not: 'current', 'held', 'queued'."""
        if serving is not None and serving.path == path and serving.mtime_ns == manifest_mtime(path):
            return "current"
        if self.held and source == "announcement":
            self._held_request = (path, source)
            return "held"
        if self._loading is not None:
            self._queued = (path, source)    # the newest request wins once the running load is done
            return "queued"
        self._loading = (path, source)

        def work() -> None:
            try:
                self._loaded = (path, source, self._load(path, source), "")
            except Exception as exc:  # CheckpointError, ValueError, torch errors: reported, the old one serves on
                self._loaded = (path, source, None, f"{type(exc).__name__}: {exc}")

        threading.Thread(target=work, name="policy-load", daemon=True).start()
        return ""

    def drop_queued(self) -> None:
        self._queued = None               # an operator's choice outranks an older queued announcement

    def take(self) -> tuple[Path, str, Served | None, str] | None:
        """The finished load, if any: (path, source, served or None, error)."""
        loaded, self._loaded = self._loaded, None
        if loaded is not None:
            self._loading = None
        return loaded

    def next_queued(self) -> tuple[Path, str] | None:
        queued, self._queued = self._queued, None
        return queued

    def hold(self, on: bool) -> tuple[Path, str] | None:
        """Hold or resume; on resume, the request that waited (to be requested again)."""
        self.held = on
        if on:
            return None
        waiting, self._held_request = self._held_request, None
        return waiting


def decision_stats(seconds: list[float]) -> dict[str, float]:
    times = np.array(seconds) * 1e3
    if times.size == 0:
        return {}
    return {"p50_ms": float(np.percentile(times, 50)), "p99_ms": float(np.percentile(times, 99)),
            "max_ms": float(times.max()), "count": int(times.size)}


def status_level(head: int | None, head_error: str, has_checkpoint: bool, has_task: bool, waiting_s: float | None,
                 unanswered: bool, last_error: str, refused: int) -> tuple[int, str]:
    """(level, message) of the node's /diagnostics report."""
    if head is None and has_checkpoint and has_task:
        return 2, f"no action: {head_error}"                       # a task this checkpoint has not learned
    if head is None:
        # Nothing to act with yet: WARN, ERROR once an observation waits (a lockstep simulator is stuck).
        waits = f"; an observation waits unanswered for {waiting_s:.1f} s" if waiting_s is not None else ""
        return (2 if unanswered or waiting_s is not None else 1), f"no action: {head_error}{waits}"
    if last_error:
        return 2, last_error
    if unanswered or refused:
        return 1, "serving; some observations or paths were rejected"
    return 0, f"serving head {head}"


REJECT_REASONS = ("wrong_length", "not_finite", "overflow", "non_finite_action", "unknown_task", "no_task",
                  "no_policy")   # with io_mapping also ros/standard_io.py's INPUT_REJECT_REASONS


@dataclasses.dataclass
class ServingStats:
    """What the node counts and times, and its /diagnostics values from them."""

    rejected: Counter = dataclasses.field(default_factory=lambda: Counter({r: 0 for r in REJECT_REASONS}))
    counts: Counter = dataclasses.field(default_factory=Counter)
    refused: Counter = dataclasses.field(default_factory=Counter)   # announced paths, by reason
    decisions: deque = dataclasses.field(default_factory=lambda: deque(maxlen=10000))
    last_decision_s: float = float("nan")
    _mark: tuple[int, int] = (0, 0)          # (decisions, rejections) at the last report

    def decided(self, seconds: float) -> None:
        self.counts["actions"] += 1
        self.last_decision_s = seconds
        self.decisions.append(seconds)

    def decision_stats(self, recent: int | None = None) -> dict[str, float]:
        return decision_stats(list(self.decisions)[-recent:] if recent else list(self.decisions))

    def report(self, served: Served | None, task: TaskSpec | None, head: int | None, last_error: str,
               waiting_s: float | None, held: bool) -> tuple[dict[str, Any], bool]:
        """(values, whether an observation was rejected since the last report)."""
        decided, rejected_before = self._mark
        rejected = sum(self.rejected.values())
        new = self.counts["actions"] - decided
        self._mark = (self.counts["actions"], rejected)
        stats = self.decision_stats(recent=new) if new else {}
        values = {
            "checkpoint": str(served.path) if served else "", "num_tasks": len(served.tasks) if served else 0,
            "task": task.describe() if task else "", "head": "" if head is None else head,
            "candidates": served.policy.acting.candidates if served else "",   # diffusion | iqn
            "actions": self.counts["actions"], "actions_with_checkpoint": served.actions if served else 0,
            "last_decision_ms": f"{self.last_decision_s * 1e3:.3f}",
            **{f"decision_{k}": (f"{v:.3f}" if isinstance(v, float) else v) for k, v in stats.items()},
            **{f"rejected_{k}": v for k, v in self.rejected.items()}, "rejected_total": rejected,
            "refused_paths": sum(self.refused.values()), **{f"refused_{k}": v for k, v in self.refused.items()},
            "load_failures": self.counts["load_failures"], "switches": self.counts["switches"],
            "reloads_held": held, "last_error": last_error,
            "observation_waiting_s": f"{waiting_s or 0.0:.1f}", "answered_late": self.counts["answered_late"],
        }
        return values, rejected > rejected_before


def parse_announcement(data: str) -> str:
    """The checkpoint path of a learner's announcement (JSON with a string `path`); ValueError otherwise."""
    payload = json.loads(data)
    path = payload.get("path") if isinstance(payload, dict) else None
    if not isinstance(path, str):
        raise ValueError("an announcement is a JSON object with a string 'path'")
    return path


def start_torch(threads: int) -> None:
    """Import torch with `threads` (one OpenMP thread unless told otherwise: without OMP_NUM_THREADS a decision
    took 15-45% longer on 2 cores, measured, even with torch.set_num_threads(1))."""
    if "torch" not in sys.modules:
        os.environ.setdefault("OMP_NUM_THREADS", str(max(1, threads)))
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
