"""The `policy` node: serves a CuGRO checkpoint, one action per observation, with the current task's head.

    ros2 run cugro_ros policy --ros-args -p checkpoint:=runs/ckpt            # a run directory or a task_NN/
    ros2 run cugro_ros policy --ros-args -p checkpoint:=runs/ckpt/task_02 -p task_index:=1   # no task topic

Topics (names relative, docs/pipeline.md): `observation` (Float64MultiArray) is answered on `action`
with the SfBC selection of the current task's critic head; `task` (latched JSON TaskSpec) picks the
head (a task the checkpoint has not learned gets no action, never a guess); `checkpoint` (latched,
the learner's announcements) hot-reloads: the new one loads in a thread beside the one in service
and is swapped in between two observations, and one that fails is reported while the old one serves
on (paths must be complete checkpoints inside `checkpoint_roots`, runs/paths.py); `~/active`
(latched JSON) is the checkpoint in service; `~/hold` (std_srvs/SetBool) holds reloads; `/diagnostics`
has decision times and the counts of served and rejected observations by reason.

With `io_mapping` (docs/mapping.md), the robot's own topics replace `observation` and `action` (ros/standard_io.py).
A bad observation (wrong length, NaN/inf, beyond float32; a stale, missing or malformed input) is refused and
counted; no non-finite action is ever published. The non-ROS parts are in runs/policy_serving.py.
"""

from __future__ import annotations

import array
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from std_msgs.msg import Float64, Float64MultiArray, String
from std_srvs.srv import SetBool

from cugro_ros.core.finite import NonFiniteActionError, ObservationError
from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.tasks import TaskSpec, TaskSpecError
from cugro_ros.ros import common
from cugro_ros.ros.parameters import SpecParameters
from cugro_ros.runs import policy_serving as serving
from cugro_ros.runs.paths import PathRefused, complete_checkpoint
from cugro_ros.runs.policy_serving import ACTING_PARAMS, PolicyParams, Served, ServingStats

ACTIVE_TOPIC = "~/active"
POLL_PERIOD_S = 0.02


class PolicyNode(Node):
    def __init__(self, **node_kwargs: Any):
        super().__init__("policy", **node_kwargs)
        self.served: Served | None = None
        self.task: TaskSpec | None = None
        self.head: int | None = None
        self.head_error = "no task spec received yet"
        self.stats = ServingStats()
        self.rejected, self.counts, self.refused = self.stats.rejected, self.stats.counts, self.stats.refused
        self.last_error = ""
        self.history: list[dict[str, Any]] = []         # every switch: checkpoint, source, time
        self._last_announcement: String | None = None
        self._pending_obs: np.ndarray | None = None      # the newest observation no head could answer yet
        self._pending_since = 0.0
        self._io: Any = None        # ros/standard_io.StandardIO, imported only when a mapping is used
        try:
            self.params = SpecParameters(self, PolicyParams, self._check, apply=self._on_parameters, judge_now=False)
            self._make_endpoints(self.params.values)
            # torch and the checkpoint last: importing torch is most of the start-up, and with the endpoints
            # made first DDS discovery runs beside it (benchmarks/bench_policy_startup.py).
            serving.start_torch(self.params.values.torch_threads)
            self.params.start()                 # judges the start-up values: loads `checkpoint`
        except Exception:
            self.destroy_node()
            raise
        self.reloads = serving.Reloads(lambda path, source: self._load(path, source, self.params.values))
        if self.params.derived is not None:
            self._switched(self.params.derived)
        self._update_head()
        roots = self.roots()
        self.get_logger().info(
            "policy ready: " + (f"serving {self.served.path} ({len(self.served.tasks)} task(s))" if self.served
                                else "no checkpoint yet, waiting for one on 'checkpoint'")
            + (f"; announcements accepted inside {[str(r) for r in roots]}" if roots
               else "; announcements refused (no checkpoint_roots)")
            + (f"; {self._io.describe()}" if self._io is not None else ""))

    def _make_endpoints(self, p: PolicyParams) -> None:
        if p.io_mapping:
            from cugro_ros.ros.standard_io import StandardIO
            from cugro_ros.runs.robot_recorder import read_mapping

            self._io = StandardIO(self, read_mapping(p.io_mapping), self._on_vector, self.rejected)
        else:
            self._action_pub = self.create_publisher(Float64MultiArray, common.ACTION_TOPIC, common.CONTROL_QOS)
            # VOLATILE reliable: what a default-QoS publisher offers; `qos_overrides./<ns>/observation.
            # subscription.reliability:=best_effort` for a sensor-data publisher.
            self.create_subscription(Float64MultiArray, common.OBS_TOPIC, self._on_observation, common.CONTROL_QOS,
                                     qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self._active_pub = self.create_publisher(String, ACTIVE_TOPIC, common.LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self._decision_pub = (self.create_publisher(Float64, "~/decision_time", 100)
                              if p.publish_decision_time else None)
        # Latched, so a policy started after the simulator gets the current spec; a VOLATILE-only client sets
        # `qos_overrides./task.subscription.durability:=volatile` (docs/interfaces.md).
        self.create_subscription(String, common.TASK_TOPIC, self._on_task, common.LATCHED_QOS,
                                 qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_subscription(String, common.CHECKPOINT_TOPIC, self._on_checkpoint, common.ANNOUNCEMENT_QOS)
        self.create_service(SetBool, "~/hold", self._on_hold)
        common.wall_timer(self, POLL_PERIOD_S, self._on_poll)
        common.wall_timer(self, p.diagnostics_period_s, self._on_diagnostics)

    # ---------------------------------------------------------------------------------------
    # Parameters and loading

    def _load(self, path: Path, source: str, p: PolicyParams) -> Served:
        sizes = (self._io.observation_size, self._io.action_size) if self._io is not None else None
        return serving.load_served(path, source, p, sizes, f"io_mapping {self._io.mapping.source}" if sizes else "")

    def _check(self, p: PolicyParams, changed: frozenset[str]) -> Any:
        """Start-up values and every set request alike (runs/policy_serving.check_request)."""
        return serving.check_request(p, changed, self.served, self._load)

    def _on_parameters(self, old: PolicyParams, new: PolicyParams, served: Served | None, names) -> None:
        if served is not None:
            self.reloads.drop_queued()
            self._serve(served, record=False)
        elif self.served is not None and any(getattr(old, k) != getattr(new, k) for k in ACTING_PARAMS):
            self.served.policy.set_acting(**serving.acting_overrides(new))
            self._active_pub.publish(common.json_msg(self.served.describe()))   # ~/active shows how it acts now
        if served is None and (old.task_index, old.seed) != (new.task_index, new.seed):
            self._update_head()
        if new.follow_announcements and not old.follow_announcements and self._last_announcement is not None:
            self._on_checkpoint(self._last_announcement)

    def roots(self) -> list[Path]:
        return [Path(r) for r in self.params.values.checkpoint_roots if r]

    # ---------------------------------------------------------------------------------------
    # Switching

    def _on_checkpoint(self, msg: String) -> None:
        self._last_announcement = msg    # kept: turning follow_announcements on later loads the newest one
        if not self.params.values.follow_announcements:
            return
        try:
            path = serving.parse_announcement(msg.data)
        except ValueError as exc:
            self.counts["bad_announcements"] += 1
            self.get_logger().warning(f"ignored a bad announcement on '{common.CHECKPOINT_TOPIC}': {exc}")
            return
        try:
            resolved = complete_checkpoint(path, self.roots())
        except PathRefused as exc:
            self.refused[exc.reason] += 1
            self.get_logger().warning(f"refused checkpoint path ({exc.reason}): {exc}")
            return
        if self.reloads.request(resolved, "announcement", self.served) == "held":
            self.get_logger().info(f"reloads are held: {resolved} waits")

    def _on_poll(self) -> None:
        loaded = self.reloads.take()
        if loaded is None:
            return
        path, _, served, error = loaded
        if served is None:
            self.counts["load_failures"] += 1
            still = f"; still serving {self.served.path}" if self.served else "; no policy in service"
            self.last_error = f"checkpoint {path} failed to load: {error}{still}"
            self.get_logger().error(self.last_error)
        else:
            self._serve(served)
        queued = self.reloads.next_queued()
        if queued is not None:
            self.reloads.request(*queued, self.served)

    def _serve(self, served: Served, record: bool = True) -> None:
        """Swap `served` in; the executor runs one callback at a time, so this falls between two observations."""
        self.last_error = ""
        self._switched(served)
        self._update_head()
        if record and self.params.values.checkpoint != str(served.path):
            self.params.record(checkpoint=str(served.path))   # `checkpoint` tells what is in service

    def _switched(self, served: Served) -> None:
        self.served = served
        self.counts["switches"] += 1
        entry = served.describe()
        self.history.append(entry)
        self._active_pub.publish(common.json_msg(entry))
        self.get_logger().info(f"serving {served.path} ({len(served.tasks)} task(s), from {served.source}, "
                               f"loaded in {served.load_seconds:.2f} s)")

    def _on_hold(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        waiting = self.reloads.hold(bool(request.data))
        response.success = True
        response.message = "reloads held" if request.data else \
            "reloads resumed" + (f": loading {waiting[0]}" if waiting else "")
        if waiting is not None:
            self.reloads.request(*waiting, self.served)
        return response

    # ---------------------------------------------------------------------------------------
    # Task, head, acting

    def _on_task(self, msg: String) -> None:
        try:
            spec = TaskSpec.from_json(msg.data)
        except TaskSpecError as exc:
            self.counts["bad_tasks"] += 1
            self.get_logger().error(f"ignored a bad task spec on '{common.TASK_TOPIC}': {exc}")
            return
        if self.task is not None and spec != self.task:
            # A switch: an unanswered observation belonged to the previous task. The first spec voids nothing:
            # an observation that came before it (start order) is this task's and is answered.
            self._pending_obs = None
        self.task = spec
        self._update_head()

    def _update_head(self) -> None:
        old = self.head
        p = self.params.values
        self.head, self.head_error = serving.head_for(self.served, self.task, p.task_index)
        if self.head is not None:
            self.served.policy.reseed(p.seed, self.head)
            if self._pending_obs is not None:
                obs, self._pending_obs = self._pending_obs, None
                self.counts["answered_late"] += 1
                self._act(obs, time.perf_counter())
        elif self.served is not None and (old is not None or self.task is not None):
            self.get_logger().error(f"no action will be sent: {self.head_error}", throttle_duration_sec=2.0)

    def _on_observation(self, msg: Float64MultiArray) -> None:
        start = time.perf_counter()
        obs = np.frombuffer(msg.data, dtype=np.float64) if isinstance(msg.data, array.array) else \
            np.asarray(msg.data, dtype=np.float64)
        self._on_vector(obs, start)

    def _on_vector(self, obs: np.ndarray, start: float) -> None:
        if self.served is None or self.head is None:
            reason = "no_policy" if self.served is None else \
                ("no_task" if self.task is None and self.params.values.task_index < 0 else "unknown_task")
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
            action = served.policy.act(obs, self.head, self.params.values.deterministic)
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
            self._action_pub.publish(Float64MultiArray(data=array.array("d", np.ascontiguousarray(
                action, dtype=np.float64).tobytes())))
        served.actions += 1
        self.stats.decided(decision)
        if self._decision_pub is not None:
            self._decision_pub.publish(Float64(data=decision * 1e3))

    # ---------------------------------------------------------------------------------------
    # Diagnostics

    def decision_stats(self, recent: int | None = None) -> dict[str, float]:
        return self.stats.decision_stats(recent)

    def _on_diagnostics(self) -> None:
        waiting_s = time.monotonic() - self._pending_since if self._pending_obs is not None else None
        values, unanswered = self.stats.report(self.served, self.task, self.head, self.last_error, waiting_s,
                                               self.reloads.held)
        level, message = serving.status_level(
            self.head, self.head_error, self.served is not None,
            self.task is not None or self.params.values.task_index >= 0, waiting_s, unanswered, self.last_error,
            sum(self.refused.values()))
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))


def main(args: list[str] | None = None) -> int:
    """Init, spin until SIGINT/SIGTERM, shut down cleanly; exit 1 on an invalid start-up configuration."""
    return common.run_node("policy", PolicyNode, (ConfigError,), 1, args=args)


if __name__ == "__main__":
    sys.exit(main())
