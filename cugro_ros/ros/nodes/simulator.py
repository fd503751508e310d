"""The `simulator` node: one task env of a task sequence, stepped in lockstep or in real time.

    ros2 run cugro_ros simulator --ros-args --params-file config/simulator.yaml -p mode:=realtime

It publishes `task` (JSON TaskSpec, latched), `observation` (latched depth 1), `transition` (the
labelled Float64MultiArray of core/transition.py, one per step), `episode_return`, `/clock` and
`/diagnostics`; it takes `action` (ros2_control command convention: only `data` is read) and offers
`~/reset`, `~/next_task` and `~/pause`. The stepping itself is runs/simulator_loop.py, the parameters
runs/simulator_setup.py; docs/interfaces.md describes topics, services, parameters and the order of
messages at a task switch. `/clock` never goes back: it counts simulated time over the node's life.
"""

from __future__ import annotations

import array
import sys
import time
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
from cugro_ros.core.simulation import ActionError, SimulationDiverged
from cugro_ros.core.tasks import TaskSpec, TaskSpecError
from cugro_ros.ros import common
from cugro_ros.ros.parameters import SpecParameters
from cugro_ros.runs.simulator_loop import RUNNING, SimulatorLoop
from cugro_ros.runs.simulator_setup import RESTART_PARAMS, SimulatorParams, check_params

EPISODE_LABELS = [("episode,return,length", 3, 3)]   # one dimension of 3 values, the label naming them
HOUSEKEEPING_PERIOD_S = 0.02  # how often a pending task start checks its settle time / subscribers


def _float_array(vector: np.ndarray) -> array.array:
    """A float64 vector as the array.array rclpy stores (a byte copy, no per-element checks)."""
    return array.array("d", np.ascontiguousarray(vector, dtype=np.float64).tobytes())


class SimulatorNode(Node):
    def __init__(self, **node_kwargs: Any):
        super().__init__("simulator", **node_kwargs)
        self.loop = SimulatorLoop(time.monotonic())
        try:
            if self.get_parameter("use_sim_time").value:
                raise ConfigError("use_sim_time must be false for the simulator: it is the node that publishes /clock")
            self.params = SpecParameters(self, SimulatorParams, check_params, apply=self._on_parameters)
        except Exception:
            self.destroy_node()
            raise
        self.add_on_set_parameters_callback(self._refuse_sim_time)

        self._task_pub = self.create_publisher(String, common.TASK_TOPIC, common.LATCHED_QOS)
        self._obs_pub = self.create_publisher(
            Float64MultiArray, common.OBS_TOPIC, common.OBSERVATION_QOS,
            event_callbacks=PublisherEventCallbacks(matched=lambda s: self.loop.matched(s.total_count,
                                                                                         time.monotonic())))
        self._transition_pub = self.create_publisher(Float64MultiArray, common.TRANSITION_TOPIC, common.STREAM_QOS)
        self._episode_pub = self.create_publisher(Float64MultiArray, common.EPISODE_TOPIC, common.STREAM_QOS)
        self._clock_pub = self.create_publisher(Clock, "/clock", common.CLOCK_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Float64MultiArray, common.ACTION_TOPIC, self._on_action, common.CONTROL_QOS,
                                 qos_overriding_options=QoSOverridingOptions.with_default_policies())
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_service(Trigger, "~/next_task", self._on_next_task)
        self.create_service(SetBool, "~/pause", self._on_pause)
        self._clock_msg = Clock()
        self._housekeeping = common.wall_timer(self, HOUSEKEEPING_PERIOD_S, self._on_housekeeping)
        common.wall_timer(self, 0.1, self._on_resend_check)
        self._realtime_timer = None
        common.wall_timer(self, self._cfg.diagnostics_period_s, self._on_diagnostics)
        self._begin_task(settle=False)
        self._configure_mode()

    @property
    def _cfg(self) -> SimulatorParams:
        return self.params.values

    @property
    def _tasks(self) -> list[TaskSpec]:
        return self.params.derived

    def _refuse_sim_time(self, params: list[Parameter]) -> SetParametersResult:
        if any(p.name == "use_sim_time" and p.value for p in params):
            return SetParametersResult(successful=False,
                                       reason="use_sim_time must stay false for the simulator: it publishes /clock")
        return SetParametersResult(successful=True)

    def _on_parameters(self, old: SimulatorParams, new: SimulatorParams, _tasks: list[TaskSpec],
                       names: frozenset[str]) -> None:
        if names & set(RESTART_PARAMS):
            self._begin_task(settle=True)
        elif self.loop.sim is not None:
            self.loop.sim.clip_actions = new.clip_actions
        if (old.mode, old.rate_hz) != (new.mode, new.rate_hz):
            self._configure_mode(previous=old.mode)

    # ---------------------------------------------------------------------------------------
    # Task lifecycle

    def _begin_task(self, settle: bool) -> None:
        """(Re)start the current task: publish its spec, then (after settling) its first observation."""
        cfg = self._cfg
        spec = self._tasks[cfg.task_index]
        sim = self.loop.begin(spec, cfg.seed, cfg.clip_actions, cfg.switch_settle_s if settle else 0.0,
                              time.monotonic())
        layout = sim.layout
        # Message templates: the labels are constant within a task, only `data` changes per step.
        self._transition_msg = common.transition_msg(layout, np.zeros(layout.width))
        self._obs_msg = Float64MultiArray()
        self._obs_msg.layout.dim = [MultiArrayDimension(label="observation", size=layout.obs_dim,
                                                        stride=layout.obs_dim)]
        # The spec is published before anything of the new task, and it is latched for late joiners.
        self._task_pub.publish(common.task_msg(spec))
        self._publish_clock()
        self.get_logger().info(
            f"task {spec.index + 1}/{len(self._tasks)} {spec.describe()} ({spec.env_id}, horizon {spec.horizon}, "
            f"seed {cfg.seed}, dt {sim.dt:g} s), mode {cfg.mode}")
        self._housekeeping.reset()
        self._on_housekeeping()

    def _on_housekeeping(self) -> None:
        # Every matched `task` reader should hold the new spec before the task's first step (a late
        # joiner's latched replay included).
        if self.loop.starts_now(time.monotonic(), self._cfg.mode == "lockstep",
                                self._obs_pub.get_subscription_count() > 0,
                                self._task_pub.wait_for_all_acked(Duration(seconds=0))):
            self._publish_observation()
        if self.loop.phase == RUNNING:
            self._housekeeping.cancel()

    def _configure_mode(self, previous: str | None = None) -> None:
        if self._realtime_timer is not None:
            self.destroy_timer(self._realtime_timer)
            self._realtime_timer = None
        cfg = self._cfg
        if cfg.mode == "realtime":
            self._realtime_timer = common.wall_timer(self, 1.0 / cfg.rate_hz, self._on_tick)
        action = self.loop.switch_mode(previous, cfg.mode) if previous else None
        if action is not None:
            self._step(action)
        self.get_logger().info(f"mode {cfg.mode}" + (f" at {cfg.rate_hz:g} Hz" if cfg.mode == "realtime" else ""))

    # ---------------------------------------------------------------------------------------
    # Stepping

    def _on_action(self, msg: Float64MultiArray) -> None:
        lockstep = self._cfg.mode == "lockstep"
        try:
            verdict, action = self.loop.take_action(np.array(msg.data, dtype=np.float64), lockstep)
        except ActionError as exc:
            self.get_logger().warning(f"action rejected ({exc.reason}): {exc}", throttle_duration_sec=1.0)
            if lockstep:   # no step; the same observation again, so that the acting node can answer it anew
                self._publish_observation()
            return
        if verdict == "stale":
            self.get_logger().warning("action dropped: the task is being (re)started (an answer to the previous "
                                      "task's last observation?)", throttle_duration_sec=1.0)
        elif verdict == "step":
            self._step(action)

    def _on_tick(self) -> None:
        """Realtime: one step per timer period with the last valid action (zero-order hold)."""
        missed = self.loop.missed
        action = self.loop.tick()
        if self.loop.missed > missed:
            self.get_logger().warning(f"realtime: no fresh action for this step, holding the last one "
                                      f"({self.loop.missed} missed so far)", throttle_duration_sec=5.0)
        if action is not None:
            self._step(action)

    def _step(self, action: np.ndarray) -> None:
        try:
            step = self.loop.step(action)
        except SimulationDiverged as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=1.0)
            self._publish_observation()   # the new episode's first observation: lockstep goes on
            return
        # One atomic message per step: (seq, episode, step, obs, action, reward, next_obs, flags).
        self._transition_msg.data = _float_array(step.vector)
        self._transition_pub.publish(self._transition_msg)
        if step.episode is not None:
            self._episode_pub.publish(common.array_msg(list(step.episode), EPISODE_LABELS))
        self._publish_clock()
        self._publish_observation()  # after the transition: the acting node sees it first

    def _publish_clock(self) -> None:
        if self._cfg.publish_clock:
            self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(self.loop.sim_time_ns, 1_000_000_000)
            self._clock_pub.publish(self._clock_msg)

    def _publish_observation(self) -> None:
        self._obs_msg.data = _float_array(self.loop.sim.obs)
        self._obs_pub.publish(self._obs_msg)
        self.loop.published_observation(time.monotonic())

    def _on_resend_check(self) -> None:
        if self.loop.resend_due(time.monotonic(), self._cfg.mode == "lockstep"):
            self.get_logger().info("observation published again: a subscriber matched while it waited unanswered")
            self._publish_observation()

    # ---------------------------------------------------------------------------------------
    # Services

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._begin_task(settle=True)
        response.success = True
        response.message = f"restarted task {self._cfg.task_index}: {self.loop.sim.spec.describe()}"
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
        response.message = (f"switched to task {nxt}: {self.loop.sim.spec.describe()}" if result.successful
                            else result.reason)
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        was = self.loop.paused
        action = self.loop.pause(bool(request.data))
        if action is not None:
            self._step(action)
        response.success = True
        response.message = ("paused" if self.loop.paused else "running") + ("" if was != self.loop.paused
                                                                            else " already")
        return response

    def _on_diagnostics(self) -> None:
        message, level, values = self.loop.report(time.monotonic(), self._cfg.mode, self._cfg.task_index,
                                                  len(self._tasks), self._obs_pub.get_subscription_count())
        self._diag_pub.publish(common.diagnostic_status(self, message, values, level))

    def destroy_node(self) -> None:
        if getattr(self, "loop", None) is not None:
            self.loop.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Init, spin until SIGINT/SIGTERM (rclpy's handlers shut the context down), exit 0; a bad value given at
    start (-p / --params-file): one line on stderr, exit 1."""
    return common.run_node("simulator", SimulatorNode, (ConfigError, TaskSpecError), 1, args=args)


if __name__ == "__main__":
    sys.exit(main())
