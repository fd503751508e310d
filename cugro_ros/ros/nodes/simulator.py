"""The `simulator` node: one task env of a task sequence, stepped in lockstep or in real time.

    ros2 run cugro_ros simulator --ros-args --params-file config/simulator.yaml -p mode:=realtime

It wraps `core.simulation.TaskSimulator` (the same seeded stepping as every in-process rollout)
and speaks standard interfaces only; docs/interfaces.md lists every topic, service and
parameter. In short:

- publishes `task` (std_msgs/String, JSON TaskSpec, latched), `observation` (Float64MultiArray,
  latched depth 1), `transition` (the labelled Float64MultiArray of core/transition.py, one per
  step), `episode_return` ([episode, return, length]), `/clock` (simulated time) and
  `/diagnostics` (about once per `diagnostics_period_s`);
- takes `action` (Float64MultiArray, ros2_control command convention: only `data` is read);
- `mode=lockstep`: the observation is published, then exactly one env step per valid action;
  `mode=realtime`: a timer steps at `rate_hz` with the last valid action held (zeros before the
  first); a step without a fresh action is counted as missed;
- services `~/reset`, `~/next_task` (std_srvs/Trigger) and `~/pause` (std_srvs/SetBool); every
  parameter is validated when set, and a refused value comes back with the reason.

A task switch or reset (service or parameter) restarts the simulation: the new spec goes out on
`task` first, then for `switch_settle_s` nothing is stepped and arriving actions are dropped as
stale (answers to the old task's last observation), then the new task's first observation is
published and `seq`, `episode` and `step` start again from 0. `/clock` never goes back: it
counts simulated time over the node's whole life.
"""

from __future__ import annotations

import array
import dataclasses
import math
import sys
import time
from collections import Counter
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos_overriding_options import QoSOverridingOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import SetBool, Trigger

from cugro_ros.core.profiles import ConfigError
from cugro_ros.core.simulation import ACTION_REJECT_REASONS, ActionError, SimulationDiverged, TaskSimulator
from cugro_ros.core.task_sequence import family_sequence, load_task_file, resolve_task_file
from cugro_ros.core.tasks import DEFAULT_HORIZON, TaskSpec, TaskSpecError, known_families
from cugro_ros.ros import common

MODES = ("lockstep", "realtime")
# Parameters that define the task sequence; changing one rebuilds it (and restarts the task).
SEQUENCE_PARAMS = ("task_file", "family", "num_tasks", "sample_seed", "horizon")
# What the family parameters define; unused (and so not settable alone) while `task_file` is set.
FAMILY_PARAMS = ("family", "num_tasks", "sample_seed")
# Parameters whose change restarts the simulation of the current task.
RESTART_PARAMS = (*SEQUENCE_PARAMS, "task_index", "seed")
EPISODE_LABELS = [("episode,return,length", 3, 3)]   # one dimension of 3 values, the label naming them
HOUSEKEEPING_PERIOD_S = 0.02  # how often a pending task start checks its settle time / subscribers
TASK_ACK_WAIT_S = 1.0  # at most this long after settling, wait for `task` readers to acknowledge the spec
# Lockstep: an observation still unanswered this long after a new `observation` subscriber matched is
# published again, so that a VOLATILE acting node started (or restarted) while the simulator waits gets
# it. The grace lets a TRANSIENT_LOCAL late joiner answer its latched replay first (no duplicate).
RESEND_GRACE_S = 0.5
STALL_WARN_S = 1.0  # lockstep: /diagnostics WARN once an observation waits longer than this


@dataclasses.dataclass(frozen=True)
class SimulatorConfig:
    """The node's parameters (see docs/interfaces.md for each one)."""

    mode: str = "lockstep"
    rate_hz: float = 50.0
    task_file: str = ""
    family: str = "halfcheetah_vel"
    num_tasks: int = 0
    sample_seed: int = -1
    horizon: int = 0
    task_index: int = 0
    seed: int = 0
    clip_actions: bool = False
    switch_settle_s: float = 0.25
    publish_clock: bool = True
    diagnostics_period_s: float = 1.0




def config_search_dirs() -> list[str]:
    """Where a relative `task_file` is looked up after the working directory."""
    from cugro_ros.core.profiles import config_dirs

    return [str(d) for d in config_dirs()]


def build_sequence(cfg: SimulatorConfig) -> list[TaskSpec]:
    """The task sequence the parameters describe; raises ConfigError naming the parameter."""
    # The family parameters are checked even while a task file is in use: a value that would fail
    # once `task_file` is cleared is refused now, not then.
    try:
        sample_seed = None if cfg.sample_seed < 0 else cfg.sample_seed
        specs = family_sequence(cfg.family, cfg.num_tasks or None, sample_seed, DEFAULT_HORIZON)
    except TaskSpecError as exc:
        raise ConfigError(f"family/num_tasks/sample_seed: {exc}") from None
    if cfg.task_file:
        try:
            specs = load_task_file(resolve_task_file(cfg.task_file, config_search_dirs()))
        except TaskSpecError as exc:
            raise ConfigError(f"task_file: {exc}") from None
    if cfg.horizon > 0:
        specs = [dataclasses.replace(s, horizon=cfg.horizon) for s in specs]
    return specs


def check_config(cfg: SimulatorConfig, tasks: list[TaskSpec]) -> None:
    """The checks that the descriptors' ranges cannot express; raises ConfigError."""
    if cfg.mode not in MODES:
        raise ConfigError(f"mode must be one of {list(MODES)}, got '{cfg.mode}'")
    if not (math.isfinite(cfg.rate_hz) and 0.1 <= cfg.rate_hz <= 10000.0):
        raise ConfigError(f"rate_hz must be in [0.1, 10000], got {cfg.rate_hz}")
    if not (math.isfinite(cfg.switch_settle_s) and 0.0 <= cfg.switch_settle_s <= 10.0):
        raise ConfigError(f"switch_settle_s must be in [0, 10], got {cfg.switch_settle_s}")
    if not (math.isfinite(cfg.diagnostics_period_s) and cfg.diagnostics_period_s > 0.0):
        raise ConfigError(f"diagnostics_period_s must be > 0, got {cfg.diagnostics_period_s}")
    if cfg.seed < 0:
        raise ConfigError(f"seed must be >= 0, got {cfg.seed}")
    if not cfg.task_file and cfg.family not in known_families():
        raise ConfigError(f"family '{cfg.family}' is unknown; known: {sorted(known_families())}")
    if not 0 <= cfg.task_index < len(tasks):
        raise ConfigError(f"task_index {cfg.task_index} is outside the task sequence (0..{len(tasks) - 1}); "
                          "set task_index together with (or before) a shorter sequence")


def _float_array(vector: np.ndarray) -> array.array:
    """A float64 vector as the array.array rclpy stores (a byte copy, no per-element checks)."""
    return array.array("d", np.ascontiguousarray(vector, dtype=np.float64).tobytes())


class SimulatorNode(Node):
    # Phases of the current task: after a switch it settles, then starts (lockstep: once an
    # observation subscriber exists), then runs.
    SETTLING, STARTING, RUNNING = "settling", "starting", "running"

    def __init__(self, **node_kwargs: Any):
        super().__init__("simulator", **node_kwargs)
        try:
            self._node_params, self._tasks = self._declare_parameters()
        except Exception:
            self.destroy_node()
            raise
        self.add_on_set_parameters_callback(self._refuse_sim_time)
        self._node_params.watch(check=self._check_request, apply=self._after_set_parameters)

        self._task_pub = self.create_publisher(String, common.TASK_TOPIC, common.LATCHED_QOS)
        self._obs_pub = self.create_publisher(
            Float64MultiArray, common.OBS_TOPIC, common.OBSERVATION_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self._on_observation_matched))
        self._obs_matches = 0           # observation subscribers matched so far (DDS total_count)
        self._matches_at_publish = 0    # ... when the observation now waiting was (re)published
        self._last_match_time = 0.0
        self._resent = 0
        self._transition_pub = self.create_publisher(Float64MultiArray, common.TRANSITION_TOPIC, common.STREAM_QOS)
        self._episode_pub = self.create_publisher(Float64MultiArray, common.EPISODE_TOPIC, common.STREAM_QOS)
        self._clock_pub = self.create_publisher(Clock, "/clock", common.CLOCK_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Float64MultiArray, common.ACTION_TOPIC, self._on_action, common.CONTROL_QOS,
                                 qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(Trigger, "~/next_task", self._on_next_task)
        self.create_service(SetBool, "~/pause", self._on_pause)

        # Lifetime counters (never reset) and per-task ones (reset by _begin_task).
        self._total_steps = 0
        self._total_episodes = 0
        self._tasks_started = 0
        self._rejected: Counter[str] = Counter({r: 0 for r in ACTION_REJECT_REASONS})
        self._clipped = 0
        self._missed = 0
        self._stale = 0
        self._diverged = 0
        self._sim_time_ns = 0
        self._paused = False
        self._sim: TaskSimulator | None = None
        self._clock_msg = Clock()

        self._housekeeping = common.wall_timer(self, HOUSEKEEPING_PERIOD_S, self._on_housekeeping)
        common.wall_timer(self, 0.1, self._on_resend_check)
        self._realtime_timer = None
        self._diag_last = (time.monotonic(), 0, 0, 0)  # time, total steps, rejections, missed
        common.wall_timer(self, self._cfg.diagnostics_period_s, self._on_diagnostics)
        self._begin_task(settle=False)
        self._configure_mode()

    # ---------------------------------------------------------------------------------------
    # Parameters

    @property
    def _cfg(self) -> SimulatorConfig:
        return self._node_params.values

    def _declare_parameters(self) -> tuple[common.NodeParameters[SimulatorConfig], list[TaskSpec]]:
        docs = {
            "mode": "lockstep: one env step per received action; realtime: a timer steps at rate_hz, holding the "
                    "last action",
            "rate_hz": "realtime mode: env steps per wall-clock second",
            "task_file": "YAML task sequence (config/tasks_*.yaml); absolute, relative to the working directory, "
                         "or a file name in the package's config/; empty: use family/num_tasks/sample_seed",
            "family": "task family when task_file is empty",
            "num_tasks": "number of tasks when task_file is empty; 0: the whole reference list (required >= 1 "
                         "with sample_seed)",
            "sample_seed": "-1: the family's reference tasks; >= 0: sample num_tasks tasks with this seed",
            "horizon": "episode length limit for every task; 0: as the task file / family says "
                       f"({DEFAULT_HORIZON} by default)",
            "task_index": "the current task in the sequence; setting it switches task",
            "seed": "episode e of a task is reset with seed + e; setting it restarts the task",
            "clip_actions": "clip out-of-bounds actions to the bounds instead of rejecting them (wrong length and "
                            "NaN/inf are always rejected)",
            "switch_settle_s": "after a task switch or reset: seconds during which arriving actions are dropped as "
                               "stale before the first observation of the new task is published",
            "publish_clock": "publish simulated time on /clock",
            "diagnostics_period_s": "seconds between /diagnostics reports",
        }
        ranges = {"rate_hz": (0.1, 10000.0), "num_tasks": (0, 10000), "sample_seed": (-1, 2**31 - 1),
                  "horizon": (0, 10**9), "task_index": (0, 10**6), "seed": (0, 2**31 - 1),
                  "switch_settle_s": (0.0, 10.0), "diagnostics_period_s": (0.01, 3600.0)}
        constraints = {"mode": "lockstep | realtime", "family": " | ".join(sorted(known_families()))}
        parameters = common.NodeParameters(self, SimulatorConfig(), docs, ranges, read_only=("diagnostics_period_s",),
                                           constraints=constraints)
        if self.get_parameter("use_sim_time").value:
            raise ConfigError("use_sim_time must be false for the simulator: it is the node that publishes /clock")
        tasks = build_sequence(parameters.values)
        check_config(parameters.values, tasks)
        return parameters, tasks

    def _refuse_sim_time(self, params: list[Parameter]) -> SetParametersResult:
        if any(p.name == "use_sim_time" and p.value for p in params):
            return SetParametersResult(successful=False,
                                       reason="use_sim_time must stay false for the simulator: it publishes /clock")
        return SetParametersResult(successful=True)

    def _check_request(self, cfg: SimulatorConfig, changes: dict[str, Any]) -> list[TaskSpec]:
        """A set request as a whole; the task sequence it gives. The reason of a refusal names the parameter."""
        tasks = build_sequence(cfg) if any(k in SEQUENCE_PARAMS for k in changes) else self._tasks
        unused = [k for k in FAMILY_PARAMS if k in changes and changes[k] != getattr(self._cfg, k)]
        if cfg.task_file and unused:   # valid (checked above), but not what is in effect
            raise ConfigError(f"{', '.join(unused)} has no effect while task_file is set ('{cfg.task_file}'); "
                              "set task_file to '' first (or in the same request)")
        check_config(cfg, tasks)
        return tasks

    def _after_set_parameters(self, old: SimulatorConfig, new: SimulatorConfig, tasks: list[TaskSpec],
                              names: set[str]) -> None:
        self._tasks = tasks
        if names & set(RESTART_PARAMS):
            self._begin_task(settle=True)
        elif self._sim is not None:
            self._sim.clip_actions = new.clip_actions
        if (old.mode, old.rate_hz) != (new.mode, new.rate_hz):
            self._configure_mode(previous=old.mode)

    # ---------------------------------------------------------------------------------------
    # Task lifecycle

    def _begin_task(self, settle: bool) -> None:
        """(Re)start the current task: publish its spec, then (after settling) its first observation."""
        spec = self._tasks[self._cfg.task_index]
        if self._sim is not None:
            self._sim.close()
        self._sim = TaskSimulator(spec, seed=self._cfg.seed, clip_actions=self._cfg.clip_actions)
        layout = self._sim.layout
        self._dt_ns = int(round(self._sim.dt * 1e9))
        # Message templates: the labels are constant within a task, only `data` changes per step.
        self._transition_msg = common.transition_msg(layout, np.zeros(layout.width))
        self._obs_msg = Float64MultiArray()
        self._obs_msg.layout.dim = [MultiArrayDimension(label="observation", size=layout.obs_dim,
                                                        stride=layout.obs_dim)]
        self._task_steps = 0
        self._task_episodes = 0
        self._last_return = float("nan")
        self._held = np.zeros(layout.act_dim)  # realtime: zero-order hold, zeros before the first action
        self._fresh = False
        self._pending: np.ndarray | None = None  # lockstep: an action that arrived while paused
        self._last_obs_time = time.monotonic()
        self._tasks_started += 1
        # The spec is published before anything of the new task, and it is latched for late joiners.
        self._task_pub.publish(common.task_msg(spec))
        self._publish_clock()
        settling = settle and self._cfg.switch_settle_s > 0
        self._phase = self.SETTLING if settling else self.STARTING
        self._settle_until = time.monotonic() + (self._cfg.switch_settle_s if settling else 0.0)
        self.get_logger().info(
            f"task {spec.index + 1}/{len(self._tasks)} {spec.describe()} ({spec.env_id}, horizon {spec.horizon}, "
            f"seed {self._cfg.seed}, dt {self._sim.dt:g} s), mode {self._cfg.mode}")
        self._housekeeping.reset()
        self._on_housekeeping()

    def _on_housekeeping(self) -> None:
        if self._phase == self.SETTLING:
            if time.monotonic() < self._settle_until:
                return
            self._phase = self.STARTING
        if self._phase == self.STARTING:
            # Lockstep waits for an observation subscriber: published to nobody, the first
            # observation would be lost for a volatile subscriber and the loop would never start.
            if self._cfg.mode == "lockstep" and self._obs_pub.get_subscription_count() == 0:
                return
            # Every matched `task` reader should hold the new spec before the task's first step
            # (a late joiner's latched replay included); give up waiting after TASK_ACK_WAIT_S.
            if (not self._task_pub.wait_for_all_acked(Duration(seconds=0))
                    and time.monotonic() < self._settle_until + TASK_ACK_WAIT_S):
                return
            self._phase = self.RUNNING
            self._publish_observation()
        self._housekeeping.cancel()

    def _configure_mode(self, previous: str | None = None) -> None:
        if self._realtime_timer is not None:
            self.destroy_timer(self._realtime_timer)
            self._realtime_timer = None
        if self._cfg.mode == "realtime":
            if previous == "lockstep" and self._pending is not None:
                self._held, self._fresh, self._pending = self._pending, True, None
            self._realtime_timer = common.wall_timer(self, 1.0 / self._cfg.rate_hz, self._on_tick)
        elif previous == "realtime" and self._fresh and self._phase == self.RUNNING and not self._paused:
            # The answer to the last published observation is already here: step it, or lockstep stalls.
            self._fresh = False
            self._step(self._held)
        self.get_logger().info(f"mode {self._cfg.mode}" + (f" at {self._cfg.rate_hz:g} Hz"
                                                           if self._cfg.mode == "realtime" else ""))

    # ---------------------------------------------------------------------------------------
    # Stepping

    def _on_action(self, msg: Float64MultiArray) -> None:
        if self._phase != self.RUNNING:
            self._stale += 1
            self.get_logger().warning("action dropped: the task is being (re)started (an answer to the previous "
                                   "task's last observation?)", throttle_duration_sec=1.0)
            return
        raw = np.array(msg.data, dtype=np.float64)
        try:
            action = self._sim.check_action(raw)
        except ActionError as exc:
            self._rejected[exc.reason] += 1
            self.get_logger().warning(f"action rejected ({exc.reason}): {exc}", throttle_duration_sec=1.0)
            if self._cfg.mode == "lockstep":
                # No step; the same observation again, so that the acting node can answer it anew.
                self._publish_observation()
            return
        if self._cfg.clip_actions and not np.array_equal(action, raw):
            self._clipped += 1
        if self._cfg.mode == "realtime":
            self._held, self._fresh = action, True
        elif self._paused:
            if self._pending is not None:
                self._stale += 1  # a second answer to one observation: the older one is dropped
            self._pending = action
        else:
            self._step(action)

    def _on_tick(self) -> None:
        """Realtime: one step per timer period with the last valid action (zero-order hold)."""
        if self._phase != self.RUNNING or self._paused:
            return
        if not self._fresh:
            self._missed += 1
            self.get_logger().warning(f"realtime: no fresh action for this step, holding the last one "
                                   f"({self._missed} missed so far)", throttle_duration_sec=5.0)
        self._fresh = False
        self._step(self._held)

    def _step(self, action: np.ndarray) -> None:
        try:
            t = self._sim.step(action)
        except SimulationDiverged as exc:
            self._diverged += 1
            self.get_logger().error(str(exc), throttle_duration_sec=1.0)
            self._publish_observation()   # the new episode's first observation: lockstep goes on
            return
        # One atomic message per step: (seq, episode, step, obs, action, reward, next_obs, flags).
        self._transition_msg.data = _float_array(self._sim.pack(t))
        self._transition_pub.publish(self._transition_msg)
        self._total_steps += 1
        self._task_steps += 1
        if t.done:
            self._task_episodes += 1
            self._total_episodes += 1
            self._last_return = t.episode_return
            self._episode_pub.publish(common.array_msg([t.episode, t.episode_return, t.step + 1], EPISODE_LABELS))
        self._sim_time_ns += self._dt_ns  # simulated time = steps so far x env dt, monotonic over tasks
        self._publish_clock()
        self._publish_observation()  # after the transition: the acting node sees it first

    def _publish_clock(self) -> None:
        if self._cfg.publish_clock:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(self._sim_time_ns, 1_000_000_000)
            self._clock_pub.publish(self._clock_msg)

    def _publish_observation(self) -> None:
        self._obs_msg.data = _float_array(self._sim.obs)
        self._obs_pub.publish(self._obs_msg)
        self._last_obs_time = time.monotonic()
        self._matches_at_publish = self._obs_matches

    def _on_observation_matched(self, status) -> None:
        if status.total_count > self._obs_matches:
            self._obs_matches = status.total_count
            self._last_match_time = time.monotonic()

    def _on_resend_check(self) -> None:
        """Lockstep: the waiting observation again for a subscriber that matched after it went out."""
        if (self._cfg.mode != "lockstep" or self._phase != self.RUNNING or self._paused or self._pending is not None
                or self._obs_matches <= self._matches_at_publish):
            return
        if time.monotonic() - max(self._last_obs_time, self._last_match_time) < RESEND_GRACE_S:
            return
        self._resent += 1
        self.get_logger().info("observation published again: a subscriber matched while it waited unanswered")
        self._publish_observation()

    # ---------------------------------------------------------------------------------------
    # Services

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._begin_task(settle=True)
        response.success = True
        response.message = f"restarted task {self._cfg.task_index}: {self._sim.spec.describe()}"
        return response

    def _on_next_task(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        nxt = self._cfg.task_index + 1
        if nxt >= len(self._tasks):
            response.success = False
            response.message = f"already at the last task ({self._cfg.task_index} of 0..{len(self._tasks) - 1})"
            return response
        # Through the parameter, so that `task_index` always tells the current task.
        result = self.set_parameters([Parameter("task_index", Parameter.Type.INTEGER, nxt)])[0]
        response.success = result.successful
        response.message = (f"switched to task {nxt}: {self._sim.spec.describe()}" if result.successful
                            else result.reason)
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        was, self._paused = self._paused, bool(request.data)
        if was and not self._paused and self._pending is not None and self._phase == self.RUNNING:
            action, self._pending = self._pending, None
            self._step(action)
        response.success = True
        response.message = ("paused" if self._paused else "running") + ("" if was != self._paused else " already")
        return response

    # ---------------------------------------------------------------------------------------
    # Diagnostics

    def _on_diagnostics(self) -> None:
        now = time.monotonic()
        last_time, last_steps, last_rejected, last_missed = self._diag_last
        rejected = sum(self._rejected.values())
        rate = (self._total_steps - last_steps) / max(now - last_time, 1e-9)
        self._diag_last = (now, self._total_steps, rejected, self._missed)
        spec = self._sim.spec
        if self._paused:
            message = "paused"
        elif self._phase != self.RUNNING:
            message = ("waiting for an observation subscriber" if self._phase == self.STARTING
                       else "switching task")
        elif self._cfg.mode == "lockstep" and now - self._last_obs_time > STALL_WARN_S:
            message = f"waiting for an action for {now - self._last_obs_time:.0f} s"
        else:
            message = f"running ({self._cfg.mode})"
        stalled = message.startswith("waiting for an action")   # lockstep: the acting node is gone or stuck
        level = 1 if rejected > last_rejected or self._missed > last_missed or stalled else 0
        values = {
            "mode": self._cfg.mode,
            "task": spec.describe(),
            "task_index": self._cfg.task_index,
            "num_tasks": len(self._tasks),
            "task_json": spec.to_json(),
            "steps": self._task_steps,
            "episodes": self._task_episodes,
            "last_episode_return": f"{self._last_return:.6g}",
            "total_steps": self._total_steps,
            "total_episodes": self._total_episodes,
            "steps_per_s": f"{rate:.1f}",
            "sim_time_s": f"{self._sim_time_ns / 1e9:.3f}",
            **{f"rejected_{reason}": n for reason, n in self._rejected.items()},
            "rejected_total": rejected,
            "clipped_actions": self._clipped,
            "missed_actions": self._missed,
            "stale_actions": self._stale,
            "paused": self._paused,
            "observation_subscribers": self._obs_pub.get_subscription_count(),
            "resent_observations": self._resent,
            "diverged_steps": self._diverged,
        }
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))

    def destroy_node(self) -> None:
        if getattr(self, "_sim", None) is not None:
            self._sim.close()
            self._sim = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Init, spin until SIGINT/SIGTERM (rclpy's handlers shut the context down), exit 0."""
    # A bad value given at start (-p / --params-file): said on stderr, exit 1.
    return common.run_node("simulator", SimulatorNode, (ConfigError, TaskSpecError), 1,
                           args=args)


if __name__ == "__main__":
    sys.exit(main())
