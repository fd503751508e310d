"""The `policy` node: serves a CuGRO checkpoint, one action per observation, with the current task's head.

    ros2 run cugro_ros policy --ros-args -p checkpoint:=runs/ckpt            # a run directory or a task_NN/
    ros2 run cugro_ros policy --ros-args -p checkpoint:=runs/ckpt/task_02 -p task_index:=1   # no task topic

Topics (names relative, see docs/pipeline.md):

- `observation` (Float64MultiArray, as the simulator publishes it): answered on `action` with
  `CuGROPolicy.act(obs, head)`, the SfBC selection with the critic head of the current task;
- `task` (std_msgs/String JSON TaskSpec, latched): picks the head: the checkpoint's task with the
  same family, index and parameters. A task the checkpoint has not learned gets no action (never
  a guess): an ERROR on /diagnostics names it, and every such observation is counted;
- `checkpoint` (std_msgs/String JSON, latched, the learner's announcements): hot reload. The new
  checkpoint is loaded in a thread beside the one in service and swapped in on the executor
  between two observations; one that fails to load is reported and the old one keeps serving.
  Paths from announcements must be complete checkpoints inside `checkpoint_roots` (runs/paths.py);
- `~/active` (latched JSON): the checkpoint in service, published at every switch;
- `~/hold` (std_srvs/SetBool): true holds reloads (the newest announcement waits), false loads it:
  an evaluation can finish with the checkpoint it started with;
- `/diagnostics`: decision time per step (last, p50, p99, max over the period), counts of served
  and rejected observations by reason.

With `io_mapping` set (a mapping file, docs/mapping.md), `observation` and `action` give way to the
robot's own topics: the observation is assembled from its JointState / Odometry / Imu / Twist /
Float64MultiArray topics and the action goes out as its Float64MultiArray, Twist or JointState
command (ros/standard_io.py); a stale, missing or malformed input is refused and counted.

`observation` is read RELIABLE/VOLATILE (any default publisher reaches it). Bad observations (wrong
length, NaN/inf, beyond float32's range) are rejected, counted and reported, and no non-finite action
is ever published; the node keeps serving. An observation that came while no policy or head was
available is answered as soon as one is (lockstep simulators wait on it), unless the task changed
meanwhile. Setting `checkpoint` loads it during the set request: a damaged one is refused there.
"""

from __future__ import annotations

import array
import dataclasses
import json
import os
import sys
import threading
import time
from collections import Counter, deque
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos_overriding_options import QoSOverridingOptions
from std_msgs.msg import Float64, Float64MultiArray, String
from std_srvs.srv import SetBool

from cugro_ros.core.finite import NonFiniteActionError, ObservationError
from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.tasks import TaskSpec, TaskSpecError
from cugro_ros.ros import common
from cugro_ros.runs.paths import PathRefused, check_complete_checkpoint, complete_checkpoint

ACTIVE_TOPIC = "~/active"
REJECT_REASONS = ("wrong_length", "not_finite", "overflow", "non_finite_action", "unknown_task", "no_task",
                  "no_policy")   # with io_mapping also ros/standard_io.py's INPUT_REJECT_REASONS
POLL_PERIOD_S = 0.02


@dataclasses.dataclass(frozen=True)
class PolicyParams:
    checkpoint: str = ""
    checkpoint_roots: tuple[str, ...] = ()
    follow_announcements: bool = True
    task_index: int = -1
    seed: int = 0
    deterministic: bool = False
    acting_steps: int = 0
    num_candidates: int = 0
    acting_candidates: str = ""
    shared_candidates: int = -1
    torch_threads: int = 1
    publish_decision_time: bool = False
    diagnostics_period_s: float = 1.0
    io_mapping: str = ""


READ_ONLY = ("torch_threads", "publish_decision_time", "diagnostics_period_s", "io_mapping")
ACTING_PARAMS = ("acting_steps", "num_candidates", "acting_candidates", "shared_candidates")


def resolve_checkpoint(path: str) -> Path:
    """A task_NN/ checkpoint, or a run directory's newest complete one; raises ConfigError."""
    from cugro_ros.core.cugro.checkpoint import CheckpointError
    from cugro_ros.runs.run_dir import latest_checkpoint

    try:
        found = latest_checkpoint(Path(path).expanduser()).resolve()
        return check_complete_checkpoint(found)
    except (CheckpointError, PathRefused) as exc:
        raise ConfigError(f"checkpoint: {exc}") from None


def check_params(p: PolicyParams) -> None:
    if p.acting_steps < 0 or p.num_candidates < 0:
        raise ConfigError("acting_steps and num_candidates must be >= 0 (0: the checkpoint's)")
    if p.acting_candidates not in ("", "diffusion", "iqn"):
        raise ConfigError(f"acting_candidates must be '', diffusion or iqn, got {p.acting_candidates!r}")
    if p.shared_candidates < -1:
        raise ConfigError(f"shared_candidates must be >= -1 (-1: the checkpoint's), got {p.shared_candidates}")
    if p.task_index < -1:
        raise ConfigError(f"task_index must be >= -1 (-1: from the task topic), got {p.task_index}")
    if p.seed < 0:
        raise ConfigError(f"seed must be >= 0, got {p.seed}")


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


def _manifest_mtime(path: Path) -> int:
    try:
        return (path / "manifest.json").stat().st_mtime_ns
    except OSError:
        return -1


class PolicyNode(Node):
    def __init__(self, **node_kwargs: Any):
        super().__init__("policy", **node_kwargs)
        try:
            self._node_params = self._declare_parameters()
            check_params(self._params)
        except Exception:
            self.destroy_node()
            raise
        self.served: Served | None = None
        self._last_announcement: String | None = None
        self._reporting_checkpoint = False

        self.task: TaskSpec | None = None
        self.head: int | None = None
        self.head_error = "no task spec received yet"
        self.rejected: Counter[str] = Counter({r: 0 for r in REJECT_REASONS})
        self.counts: Counter[str] = Counter()
        self.refused: Counter[str] = Counter()
        self.last_error = ""
        self.history: list[dict[str, Any]] = []        # every switch: checkpoint, source, time
        self._pending_obs: np.ndarray | None = None     # the newest observation no head could answer yet
        self._pending_since = 0.0                          # monotonic time it arrived
        self._held = False
        self._held_request: tuple[Path, str] | None = None
        self._loading: tuple[Path, str] | None = None
        self._queued: tuple[Path, str] | None = None
        self._loaded: tuple[Path, str, Served | None, str] | None = None
        self._decision_s: deque[float] = deque(maxlen=10000)
        self._last_decision_s = float("nan")
        self._diag_mark = (0, 0)   # (decisions, rejections) at the last report

        self._io: Any = None          # ros/standard_io.StandardIO, imported only when a mapping is used
        if self._params.io_mapping:
            try:
                from cugro_ros.ros.standard_io import StandardIO, read_mapping

                self._io = StandardIO(self, read_mapping(self._params.io_mapping), self._on_vector, self.rejected)
            except Exception:
                self.destroy_node()
                raise
        else:
            self._action_pub = self.create_publisher(Float64MultiArray, common.ACTION_TOPIC, common.CONTROL_QOS)
        self._active_pub = self.create_publisher(String, ACTIVE_TOPIC, common.LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._action_msg = Float64MultiArray()
        self._decision_pub = (self.create_publisher(Float64, "~/decision_time", 100)
                              if self._params.publish_decision_time else None)
        # Latched, so a policy started after the simulator gets the current spec; a client that can only
        # publish VOLATILE sets `qos_overrides./task.subscription.durability:=volatile` (docs/interfaces.md).
        self.create_subscription(String, common.TASK_TOPIC, self._on_task, common.LATCHED_QOS,
                                 qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_subscription(String, common.CHECKPOINT_TOPIC, self._on_checkpoint, common.ANNOUNCEMENT_QOS)
        # VOLATILE reliable: what a default-QoS publisher (robot driver, `ros2 topic pub`) offers; the
        # simulator resends a waiting observation to a late subscriber. `qos_overrides./<ns>/observation.
        # subscription.reliability:=best_effort` for a sensor-data publisher.
        if self._io is None:
            self.create_subscription(Float64MultiArray, common.OBS_TOPIC, self._on_observation, common.CONTROL_QOS,
                                     qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_service(SetBool, "~/hold", self._on_hold)
        common.wall_timer(self, POLL_PERIOD_S, self._on_poll)
        common.wall_timer(self, self._params.diagnostics_period_s, self._on_diagnostics)
        # torch and the checkpoint last: importing torch is most of the node's start-up (1.3 s of 1.8 s here,
        # benchmarks/bench_policy_startup.py), and with the endpoints made first DDS discovery runs beside it
        # in the middleware's threads, so the first observation can come as soon as the checkpoint is in.
        try:
            self._start_torch()
            if self._params.checkpoint:
                self.served = self._load_checked(self._params.checkpoint, "parameter")
        except Exception:
            self.destroy_node()
            raise
        self._node_params.watch(check=self._check_request, apply=self._after_set_parameters)
        if self.served is not None:
            self._switched(self.served)
        self._update_head()
        roots = self.roots()
        self.get_logger().info(
            "policy ready: " + (f"serving {self.served.path} ({len(self.served.tasks)} task(s))" if self.served
                                else "no checkpoint yet, waiting for one on 'checkpoint'")
            + (f"; announcements accepted inside {[str(r) for r in roots]}" if roots
               else "; announcements refused (no checkpoint_roots)"))

    def _start_torch(self) -> None:
        if "torch" not in sys.modules:
            # One OpenMP thread unless told otherwise: without OMP_NUM_THREADS a decision took 15-45%
            # longer on 2 cores (measured), even with torch.set_num_threads(1).
            os.environ.setdefault("OMP_NUM_THREADS", str(max(1, self._params.torch_threads)))
        import torch

        if self._params.torch_threads > 0:
            torch.set_num_threads(self._params.torch_threads)

    # ---------------------------------------------------------------------------------------
    # Parameters

    @property
    def _params(self) -> PolicyParams:
        return self._node_params.values

    def _declare_parameters(self) -> common.NodeParameters[PolicyParams]:
        d = PolicyParams()
        docs = {
            "checkpoint": "checkpoint to serve: a task_NN/ directory or a run directory (its newest); setting it "
                          "loads it (hot reload)",
            "checkpoint_roots": "directories inside which checkpoints from announcements are accepted "
                                "(empty: the run directory of `checkpoint`, if set)",
            "follow_announcements": "load every checkpoint announced on `checkpoint`",
            "task_index": "-1: the head comes from the task topic; >= 0: always act with this task's head",
            "seed": "seed of the acting draws; reseeded to seed + 7919 k at every task message (head k)",
            "deterministic": "arg-max over the candidates instead of the softmax draw",
            "acting_steps": "diffusion solver steps per decision (0: the checkpoint's acting.steps)",
            "num_candidates": "candidate actions per decision (0: the checkpoint's acting.num_candidates)",
            "acting_candidates": "where the candidates come from: diffusion (the ODE), iqn (the one-pass model, "
                                 "if the checkpoint was trained with one_pass.enabled) or '' (the checkpoint's)",
            "shared_candidates": "how many of the candidates come from the shared mu(a | s) "
                                 "(acting.shared_candidates, ours; needs a checkpoint trained with "
                                 "behavior.condition_dropout > 0; -1: the checkpoint's)",
            "torch_threads": "torch threads for acting",
            "publish_decision_time": "also publish each decision's time (ms, std_msgs/Float64) on ~/decision_time, "
                                     "after its action (for latency measurements)",
            "diagnostics_period_s": "seconds between /diagnostics reports",
            "io_mapping": "a mapping file (docs/mapping.md): observations from the robot's standard topics, "
                          "actions as its standard command; empty: the observation and action topics",
        }
        ranges = {"task_index": (-1, 10**6), "seed": (0, 2**31 - 1), "acting_steps": (0, 10**4),
                  "num_candidates": (0, 10**5), "shared_candidates": (-1, 10**5), "torch_threads": (0, 256),
                  "diagnostics_period_s": (0.01, 3600.0)}
        return common.NodeParameters(self, d, docs, ranges, read_only=READ_ONLY)

    def _check_request(self, new: PolicyParams, changes: dict[str, Any]) -> Served | None:
        """A set request as a whole; a new `checkpoint` is loaded here, so a damaged one is refused at set
        time (the executor waits for the load) and the parameter never names one not in service."""
        if self._reporting_checkpoint:       # the node itself records the checkpoint now in service
            return None
        check_params(new)
        served = None
        if "checkpoint" in changes and new.checkpoint:
            served = self._load_checked(new.checkpoint, "parameter", new)
        current = served or self.served
        tasks = current.tasks if current is not None else None
        if "task_index" in changes and tasks is not None and new.task_index >= len(tasks):
            raise ConfigError(f"task_index {new.task_index} is not learned by the checkpoint in service "
                              f"(it knows tasks 0..{len(tasks) - 1})")
        if current is not None and served is None and set(changes) & set(ACTING_PARAMS):
            # the checkpoint in service must be able to act so (e.g. iqn needs its one-pass model)
            current.policy.acting_config(**self._acting_overrides(new))
        return served

    def _after_set_parameters(self, old: PolicyParams, new: PolicyParams, served: Served | None,
                              _names: set[str]) -> None:
        if self._reporting_checkpoint:
            return
        if served is not None:
            self._queued = None                 # an operator's choice outranks an older queued announcement
            self._serve(served)
        elif self.served is not None and any(getattr(old, k) != getattr(new, k) for k in ACTING_PARAMS):
            self.served.policy.set_acting(**self._acting_overrides())
            self._active_pub.publish(common.json_msg(self.served.describe()))   # ~/active shows how it acts now
        if served is None and (old.task_index, old.seed) != (new.task_index, new.seed):
            self._update_head()
        if new.follow_announcements and not old.follow_announcements and self._last_announcement is not None:
            self._on_checkpoint(self._last_announcement)

    def roots(self) -> list[Path]:
        if self._params.checkpoint_roots:
            return [Path(r) for r in self._params.checkpoint_roots if r]
        if self._params.checkpoint:
            try:
                found = resolve_checkpoint(self._params.checkpoint)
            except ConfigError:
                return []
            return [found.parent]
        return []

    # ---------------------------------------------------------------------------------------
    # Loading and switching

    def _acting_overrides(self, params: PolicyParams | None = None) -> dict[str, Any]:
        p = params or self._params
        return {"steps": p.acting_steps or None, "num_candidates": p.num_candidates or None,
                "candidates": p.acting_candidates or None,
                "shared_candidates": None if p.shared_candidates < 0 else p.shared_candidates}

    def _load(self, path: Path, source: str, params: PolicyParams | None = None) -> Served:
        from cugro_ros.core.cugro.policy import CuGROPolicy

        params = params or self._params
        start = time.perf_counter()
        policy = CuGROPolicy.from_checkpoint(path, seed=params.seed, **self._acting_overrides(params))
        if self._io is not None and (policy.state_dim, policy.action_dim) != (self._io.observation_size,
                                                                             self._io.action_size):
            raise ConfigError(f"{path} takes {policy.state_dim} observation and {policy.action_dim} action values; "
                              f"io_mapping {self._io.mapping.source} gives {self._io.observation_size} and "
                              f"{self._io.action_size}")
        return Served(policy, path, _manifest_mtime(path), source, time.perf_counter() - start)

    def _load_checked(self, checkpoint: str, source: str, params: PolicyParams | None = None) -> Served:
        """Load the `checkpoint` parameter's value; any failure is one ConfigError naming the path and why."""
        path = resolve_checkpoint(checkpoint)
        try:
            return self._load(path, source, params)
        except Exception as exc:  # CheckpointError, unpickling/zip errors of a damaged file, shape mismatches
            raise ConfigError(f"checkpoint {path} failed to load: {type(exc).__name__}: {exc}") from None

    def _on_checkpoint(self, msg: String) -> None:
        self._last_announcement = msg    # kept: turning follow_announcements on later loads the newest one
        if not self._params.follow_announcements:
            return
        try:
            payload = json.loads(msg.data)
            path = payload["path"] if isinstance(payload, dict) else None
            if not isinstance(path, str):
                raise ValueError("an announcement is a JSON object with a string 'path'")
        except (ValueError, KeyError) as exc:
            self.counts["bad_announcements"] += 1
            self.get_logger().warning(f"ignored a bad announcement on '{common.CHECKPOINT_TOPIC}': {exc}")
            return
        try:
            resolved = complete_checkpoint(path, self.roots())
        except PathRefused as exc:
            self.refused[exc.reason] += 1
            self.get_logger().warning(f"refused checkpoint path ({exc.reason}): {exc}")
            return
        self._request(resolved, "announcement")

    def _request(self, path: Path, source: str) -> None:
        """Load `path` beside the policy in service (unless it is the one in service, unchanged)."""
        if self.served is not None and self.served.path == path \
                and self.served.mtime_ns == _manifest_mtime(path):
            return
        if self._held and source == "announcement":
            self._held_request = (path, source)
            self.get_logger().info(f"reloads are held: {path} waits")
            return
        if self._loading is not None:
            self._queued = (path, source)   # the newest request wins once the running load is done
            return
        self._loading = (path, source)

        def work() -> None:
            try:
                self._loaded = (path, source, self._load(path, source), "")
            except Exception as exc:  # CheckpointError, ValueError, torch errors: reported, old one serves on
                self._loaded = (path, source, None, f"{type(exc).__name__}: {exc}")

        threading.Thread(target=work, name="policy-load", daemon=True).start()

    def _on_poll(self) -> None:
        if self._loaded is None:
            return
        path, source, served, error = self._loaded
        self._loaded, self._loading = None, None
        if served is None:
            self.counts["load_failures"] += 1
            still = f"; still serving {self.served.path}" if self.served else "; no policy in service"
            self.last_error = f"checkpoint {path} failed to load: {error}{still}"
            self.get_logger().error(self.last_error)
        else:
            self._serve(served)
        if self._queued is not None:
            queued, self._queued = self._queued, None
            self._request(*queued)

    def _serve(self, served: Served) -> None:
        """Swap `served` in; the executor runs one callback at a time, so this falls between two observations."""
        self.served = served
        self.last_error = ""
        self._switched(served)
        self._update_head()
        # `checkpoint` tells what is in service, whoever chose it (parameter or announcement).
        if self._params.checkpoint != str(served.path):
            self._reporting_checkpoint = True
            try:   # the post-set callback records it in `_params`
                self.set_parameters([Parameter("checkpoint", Parameter.Type.STRING, str(served.path))])
            finally:
                self._reporting_checkpoint = False

    def _switched(self, served: Served) -> None:
        self.counts["switches"] += 1
        entry = served.describe()
        self.history.append(entry)
        self._active_pub.publish(common.json_msg(entry))
        self.get_logger().info(f"serving {served.path} ({len(served.tasks)} task(s), from {served.source}, "
                               f"loaded in {served.load_seconds:.2f} s)")

    def _on_hold(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self._held = bool(request.data)
        response.success = True
        if self._held:
            response.message = "reloads held"
        else:
            waiting, self._held_request = self._held_request, None
            response.message = "reloads resumed" + (f": loading {waiting[0]}" if waiting else "")
            if waiting is not None:
                self._request(*waiting)
        return response

    # ---------------------------------------------------------------------------------------
    # Task and head

    def _on_task(self, msg: String) -> None:
        try:
            spec = TaskSpec.from_json(msg.data)
        except TaskSpecError as exc:
            self.counts["bad_tasks"] += 1
            self.get_logger().error(f"ignored a bad task spec on '{common.TASK_TOPIC}': {exc}")
            return
        if self.task is not None and spec != self.task:
            # A switch: an unanswered observation belonged to the previous task. The first spec voids
            # nothing: an observation that came before it (start order) is this task's and is answered.
            self._pending_obs = None
        self.task = spec
        self._update_head()

    def _update_head(self) -> None:
        """Which critic head the current task uses, or why there is none."""
        old = self.head
        self.head, self.head_error = None, ""
        if self.served is None:
            self.head_error = "no checkpoint loaded yet"
        elif self._params.task_index >= 0:
            if self._params.task_index < len(self.served.tasks):
                self.head = self._params.task_index
            else:
                self.head_error = (f"task_index {self._params.task_index} is not learned by {self.served.path} "
                                   f"(it knows tasks 0..{len(self.served.tasks) - 1})")
        elif self.task is None:
            self.head_error = "no task spec received yet on 'task'"
        else:
            spec = self.task
            for k, known in enumerate(self.served.tasks):
                if (known.family, known.index, known.params) == (spec.family, spec.index, spec.params):
                    self.head = k
                    break
            else:
                known = ", ".join(t.describe() for t in self.served.tasks)
                self.head_error = f"task {spec.describe()} is not learned by {self.served.path} (it knows: {known})"
        if self.head is not None:
            self.served.policy.reseed(self._params.seed, self.head)
            if self._pending_obs is not None:
                obs, self._pending_obs = self._pending_obs, None
                self.counts["answered_late"] += 1
                self._act(obs, time.perf_counter())
        elif self.served is not None and (old is not None or self.task is not None):
            self.get_logger().error(f"no action will be sent: {self.head_error}", throttle_duration_sec=2.0)

    # ---------------------------------------------------------------------------------------
    # Acting

    def _on_observation(self, msg: Float64MultiArray) -> None:
        start = time.perf_counter()
        obs = np.frombuffer(msg.data, dtype=np.float64) if isinstance(msg.data, array.array) else \
            np.asarray(msg.data, dtype=np.float64)
        self._on_vector(obs, start)

    def _on_vector(self, obs: np.ndarray, start: float) -> None:
        if self.served is None or self.head is None:
            reason = "no_policy" if self.served is None else ("no_task" if self.task is None and
                                                               self._params.task_index < 0 else "unknown_task")
            self.rejected[reason] += 1
            if self._pending_obs is None:
                self._pending_since = time.monotonic()
            self._pending_obs = obs.copy()   # answered as soon as a head is available (lockstep waits on it)
            log = self.get_logger().warning if reason == "no_policy" else self.get_logger().error
            log(f"observation not answered yet: {self.head_error}", throttle_duration_sec=2.0)
            return
        self._act(obs, start)

    def _act(self, obs: np.ndarray, start: float) -> None:
        served = self.served
        if obs.shape != (served.policy.state_dim,):
            self.rejected["wrong_length"] += 1
            self.get_logger().warning(f"observation rejected: {obs.size} values, {served.path} takes "
                                   f"{served.policy.state_dim}", throttle_duration_sec=1.0)
            return
        try:
            action = served.policy.act(obs, self.head, self._params.deterministic)
        except ObservationError as exc:      # NaN/inf, or beyond the float32 range the networks compute in
            self.rejected[exc.reason] += 1
            self.get_logger().warning(f"observation rejected ({exc.reason}): {exc}", throttle_duration_sec=1.0)
            return
        except NonFiniteActionError as exc:  # never published: a non-finite command is worse than none
            self.rejected["non_finite_action"] += 1
            self.get_logger().error(f"no action sent: {exc}", throttle_duration_sec=1.0)
            return
        decision = time.perf_counter() - start       # observation callback entered -> action ready
        if self._io is not None:
            self._io.publish(action)
        else:
            self._action_msg.data = array.array("d", np.ascontiguousarray(action, dtype=np.float64).tobytes())
            self._action_pub.publish(self._action_msg)
        served.actions += 1
        self.counts["actions"] += 1
        self._last_decision_s = decision
        self._decision_s.append(decision)
        if self._decision_pub is not None:
            self._decision_pub.publish(Float64(data=decision * 1e3))

    # ---------------------------------------------------------------------------------------
    # Diagnostics

    def decision_stats(self, recent: int | None = None) -> dict[str, float]:
        times = np.array(list(self._decision_s)[-recent:] if recent else self._decision_s) * 1e3
        if times.size == 0:
            return {}
        return {"p50_ms": float(np.percentile(times, 50)), "p99_ms": float(np.percentile(times, 99)),
                "max_ms": float(times.max()), "count": int(times.size)}

    def _on_diagnostics(self) -> None:
        decided, rejected_before = self._diag_mark
        rejected = sum(self.rejected.values())
        new = self.counts["actions"] - decided
        self._diag_mark = (self.counts["actions"], rejected)
        stats = self.decision_stats(recent=new) if new else {}
        values: dict[str, Any] = {
            "checkpoint": str(self.served.path) if self.served else "",
            "num_tasks": len(self.served.tasks) if self.served else 0,
            "task": self.task.describe() if self.task else "",
            "head": "" if self.head is None else self.head,
            "candidates": self.served.policy.acting.candidates if self.served else "",   # diffusion | iqn
            "actions": self.counts["actions"],
            "actions_with_checkpoint": self.served.actions if self.served else 0,
            "last_decision_ms": f"{self._last_decision_s * 1e3:.3f}",
            **{f"decision_{k}": (f"{v:.3f}" if isinstance(v, float) else v) for k, v in stats.items()},
            **{f"rejected_{k}": v for k, v in self.rejected.items()},
            "rejected_total": rejected,
            "refused_paths": sum(self.refused.values()),
            **{f"refused_{k}": v for k, v in self.refused.items()},
            "load_failures": self.counts["load_failures"],
            "switches": self.counts["switches"],
            "reloads_held": self._held,
            "last_error": self.last_error,
        }
        unanswered = rejected > rejected_before
        waiting_s = time.monotonic() - self._pending_since if self._pending_obs is not None else 0.0
        values["observation_waiting_s"] = f"{waiting_s:.1f}"
        values["answered_late"] = self.counts["answered_late"]
        if self.head is None and self.served is not None and (self.task is not None or self._params.task_index >= 0):
            level, message = 2, f"no action: {self.head_error}"        # a task this checkpoint has not learned
        elif self.head is None:
            # Nothing to act with yet: WARN, ERROR once an observation waits (a lockstep simulator is stuck).
            level = 2 if unanswered or self._pending_obs is not None else 1
            message = f"no action: {self.head_error}" + (f"; an observation waits unanswered for {waiting_s:.1f} s"
                                                         if self._pending_obs is not None else "")
        elif self.last_error:
            level, message = 2, self.last_error
        elif unanswered or sum(self.refused.values()):
            level, message = 1, "serving; some observations or paths were rejected"
        else:
            level, message = 0, f"serving head {self.head}"
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))


def main(args: list[str] | None = None) -> int:
    """Init, spin until SIGINT/SIGTERM, shut down cleanly; exit 1 on an invalid start-up configuration."""
    return common.run_node("policy", PolicyNode, (ConfigError,), 1, args=args)


if __name__ == "__main__":
    sys.exit(main())
