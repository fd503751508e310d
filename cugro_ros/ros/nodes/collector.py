"""The `collector` node: a SAC/TD3 behavior agent that learns while it acts in the simulator node.

    ros2 run cugro_ros collector --ros-args -p profile:=cpu -p seed:=0 -p output_dir:=runs/datasets

In lockstep with the simulator, over its topics (names relative, see docs/interfaces.md):

- `task` (std_msgs/String, latched): a new spec starts a fresh agent (`core.collect.build_loop_for`);
- `observation` (Float64MultiArray): answered with one action on `action` from the agent
  (uniform random during warm-up), but only once the transition of the previous action is in,
  so the agent acts exactly as in `cugro collect` (observe, update, then act);
- `transition` (labelled Float64MultiArray): parsed with `common.parse_transition` and handed
  to `AgentLoop.observe`, which stores it and does the update(s) past warm-up.

After `steps_per_task` transitions it stops acting, evaluates the agent and a uniform-random
policy on a local `TaskSimulator` in short timer slices (the executor stays responsive), saves the
dataset to `output_dir` (if set), publishes a JSON report on the latched `~/done` and asks the
simulator for the next task through its `next_task` std_srvs/Trigger service. `/diagnostics`
reports steps, steps/s, updates/s and the last episode return about once per second.

With the simulator and this node both given seed S, the datasets equal `cugro collect --seed S`
transition for transition (the env is seeded with S, the agent with `task_seed(S, index)`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from typing import Any

import numpy as np
import torch
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from cugro_ros.core.agents import AGENTS, AgentLoop
from cugro_ros.core.finite import ObservationError, check_model_input
from cugro_ros.core.progress import LineBar, ProgressLog
from cugro_ros.core.simulation import Transition
from cugro_ros.core.tasks import TaskSpec, TaskSpecError
from cugro_ros.ros import common
from cugro_ros.runs.collect import (
    CollectConfig,
    ConfigError,
    build_loop_for,
    finish_dataset,
    load_profile,
    reference_evaluations,
    report_step,
    save_dataset,
    task_seed,
)

DONE_TOPIC = "~/done"  # std_msgs/String, JSON report of the last finished task, latched
POLL_PERIOD_S = 0.05   # how often the executor checks on the next-task service call
EVAL_PERIOD_S = 0.001  # evaluation timer period while a finished task is being evaluated
EVAL_SLICE_STEPS = 50  # env steps per evaluation timer callback (a few ms: the executor stays responsive)
REPORTED_METADATA = ("agent", "updates", "seed", "agent_seed", "wall_time_s", "foreign_transitions", "steps_per_s",
                     "warmup_steps_per_s", "learning_steps_per_s")


@dataclasses.dataclass(frozen=True)
class CollectorParams:
    """The node's parameters (described in `_declare_parameters` and docs/collection.md)."""

    profile: str = "cpu"
    agent: str = ""
    steps_per_task: int = 0
    warmup_steps: int = -1
    seed: int = 0
    output_dir: str = ""
    request_next_task: bool = True
    next_task_service: str = "simulator/next_task"
    max_tasks: int = 0
    exit_when_done: bool = False
    diagnostics_period_s: float = 1.0
    log_period_s: float = 10.0




def resolve_config(p: CollectorParams) -> CollectConfig:
    """The collection profile with the node's overrides; raises ConfigError naming the parameter."""
    if p.agent not in ("", "auto", *AGENTS):
        raise ConfigError(f"agent must be '', auto or one of {sorted(AGENTS)}, got '{p.agent}'")
    if p.steps_per_task < 0:
        raise ConfigError(f"steps_per_task must be >= 0 (0: the profile's), got {p.steps_per_task}")
    if p.warmup_steps < -1:
        raise ConfigError(f"warmup_steps must be >= -1 (-1: the profile's), got {p.warmup_steps}")
    if p.seed < 0 or p.max_tasks < 0:
        raise ConfigError("seed and max_tasks must be >= 0")
    if not (math.isfinite(p.log_period_s) and p.log_period_s > 0):
        raise ConfigError(f"log_period_s must be > 0, got {p.log_period_s}")
    try:
        config = load_profile(p.profile)
    except ConfigError as exc:
        raise ConfigError(f"profile: {exc}") from None
    return config.replace(steps=p.steps_per_task or None, agent=p.agent or None,
                          warmup_steps=None if p.warmup_steps < 0 else p.warmup_steps)


@dataclasses.dataclass
class TaskRun:
    """The collection of one task: its spec, config, agent loop and bookkeeping."""

    spec: TaskSpec
    config: CollectConfig
    loop: AgentLoop
    progress: LineBar
    seed: int                                # the collector's seed when the task began (the agent's)
    started: float = dataclasses.field(default_factory=time.perf_counter)
    awaiting: np.ndarray | None = None       # the action sent, until its transition is in
    pending_obs: np.ndarray | None = None    # an observation that arrived before that transition
    last_seq: int = -1
    foreign: int = 0                         # transitions whose action is not the one this node sent
    seq_gaps: int = 0
    finished: bool = False
    wall: float = 0.0                        # seconds from the task spec to the last transition
    evaluations: tuple = ()                  # (behavior, random) core.collect.Evaluation, once finished


class CollectorNode(Node):
    IDLE, COLLECTING, FINISHING, DONE = "waiting for a task", "collecting", "evaluating", "done"

    def __init__(self, **node_kwargs: Any):
        super().__init__("collector", **node_kwargs)
        try:
            self._node_params = self._declare_parameters()
            self._config = resolve_config(self._params)  # ConfigError on bad start-up parameters
        except Exception:
            self.destroy_node()
            raise
        self._node_params.watch(check=lambda new, changes: resolve_config(new), apply=self._after_set_parameters)
        torch.set_num_threads(1)

        self._action_pub = self.create_publisher(Float64MultiArray, common.ACTION_TOPIC, common.CONTROL_QOS)
        self._done_pub = self.create_publisher(String, DONE_TOPIC, common.LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(String, common.TASK_TOPIC, self._on_task, common.LATCHED_QOS,
                                 qos_overriding_options=QoSOverridingOptions.with_default_policies())
        # VOLATILE: compatible with any reliable publisher; a lockstep simulator resends to a late joiner.
        self.create_subscription(Float64MultiArray, common.OBS_TOPIC, self._on_observation, common.CONTROL_QOS)
        self.create_subscription(Float64MultiArray, common.TRANSITION_TOPIC, self._on_transition, common.STREAM_QOS)
        self._next_task = self.create_client(Trigger, self._params.next_task_service)

        self.state = self.IDLE
        self.task_run: TaskRun | None = None
        self.reports: list[dict[str, Any]] = []   # one per finished task, as published on ~/done
        self.finished = False                      # exit_when_done: main() stops spinning
        self._early_obs: np.ndarray | None = None  # an observation that came before the first task spec
        self._finishing: list[TaskRun] = []  # finished tasks whose evaluation is under way
        self._unsent_action: np.ndarray | None = None  # an action waiting for `action` to be matched
        self._want_next = False
        self._next_future = None
        self._counts = {"bad_tasks": 0, "bad_observations": 0, "bad_transitions": 0, "ignored_transitions": 0,
                        "abandoned_tasks": 0, "failed_tasks": 0, "task_restarts": 0, "non_finite_actions": 0}
        self._collection_over = False
        self._diag_last = (time.monotonic(), 0, 0)
        common.wall_timer(self, self._params.diagnostics_period_s, self._on_diagnostics)
        common.wall_timer(self, POLL_PERIOD_S, self._on_poll)
        self._eval_timer = common.wall_timer(self, EVAL_PERIOD_S, self._on_evaluate)
        self._eval_timer.cancel()  # reset() when a task finishes
        self.get_logger().info(f"collector ready: profile '{self._config.name}', {self._config.steps} steps per "
                               f"task ({self._config.warmup_steps} warm-up), agent {self._config.agent}, "
                               f"seed {self._params.seed}; waiting for a task on '{common.TASK_TOPIC}'")

    # ---------------------------------------------------------------------------------------
    # Parameters

    @property
    def _params(self) -> CollectorParams:
        return self._node_params.values

    def _declare_parameters(self) -> common.NodeParameters[CollectorParams]:
        later = " (applies from the next task)"
        docs = {
            "profile": "collection profile: a name (config/collect_<name>.yaml: test, demo, cpu, paper) or a YAML "
                       "path" + later,
            "agent": "'' (the profile's), auto (td3 for halfcheetah_vel, sac otherwise), sac, td3, the seed-002 "
                     "agents dqn / q_learning / sarsa (discrete: the two ends of a 1-D action range) and ac / ppo / "
                     "trpo, or pid / hysteresis (pump_turbine: its calibrated controllers with exploration noise)"
                     + later,
            "steps_per_task": "env steps (= dataset size) per task; 0: the profile's" + later,
            "warmup_steps": "uniform-random steps before updates start; -1: the profile's" + later,
            "seed": "base seed: the agent of task k is seeded with seed + 100000 k; give the simulator the same "
                    "seed to reproduce `cugro collect --seed`" + later,
            "output_dir": "directory for one dataset file per task; empty: do not save",
            "request_next_task": "after a task, call the simulator's next_task service",
            "next_task_service": "the simulator's std_srvs/Trigger next-task service",
            "max_tasks": "stop after this many tasks; 0: until the simulator has no next task",
            "exit_when_done": "exit the node after the last task",
            "diagnostics_period_s": "seconds between /diagnostics reports",
            "log_period_s": "seconds between progress log lines (steps/s, return, ETA)",
        }
        ranges = {"steps_per_task": (0, 10**9), "warmup_steps": (-1, 10**9), "seed": (0, 2**31 - 1),
                  "max_tasks": (0, 10**6), "diagnostics_period_s": (0.01, 3600.0), "log_period_s": (0.1, 3600.0)}
        return common.NodeParameters(
            self, CollectorParams(), docs, ranges, read_only=("next_task_service", "diagnostics_period_s"),
            constraints={"agent": "'' | auto | " + " | ".join(AGENTS)})

    def _after_set_parameters(self, old: CollectorParams, new: CollectorParams, config: Any, names: set[str]) -> None:
        """The resolved config in effect; what a finished collection does with `exit_when_done` /
        `request_next_task` set after it ended."""
        self._config = config
        names &= {"exit_when_done", "request_next_task"}
        if not names or self.state != self.DONE:
            return                      # (also QoS-override declarations) read when the current task is reported
        if "exit_when_done" in names and self._params.exit_when_done and self._collection_over:
            self.finished = True
        if "request_next_task" in names and self._params.request_next_task and not self._collection_over:
            self._want_next = True

    # ---------------------------------------------------------------------------------------
    # Topics

    def _on_task(self, msg: String) -> None:
        try:
            spec = TaskSpec.from_json(msg.data)
        except TaskSpecError as exc:
            self._counts["bad_tasks"] += 1
            self.get_logger().error(f"ignored a bad task spec on '{common.TASK_TOPIC}': {exc}")
            return
        if self.task_run is not None and spec == self.task_run.spec:
            # DDS delivers a sample once per reader: the same spec again is the simulator restarting the
            # task (`~/reset`, a restart parameter, a new simulator). It dropped the action in flight, so
            # nothing is awaited any more; the agent and its buffer carry on.
            if self.state == self.COLLECTING:
                run = self.task_run
                run.awaiting = run.pending_obs = self._unsent_action = None
                run.last_seq = -1
                self._counts["task_restarts"] += 1
                self.get_logger().info(f"task {spec.describe()} restarted by the simulator: the stream starts "
                                       "again, the agent carries on")
            return
        if self.state == self.COLLECTING:
            self._counts["abandoned_tasks"] += 1
            self.get_logger().warning(f"task switched to {spec.describe()} after {self.task_run.loop.steps} of "
                                   f"{self.task_run.config.steps} steps of {self.task_run.spec.describe()}: abandoned")
        first = self.task_run is None
        self._unsent_action = None
        config = self._config
        loop = build_loop_for(spec, config, self._params.seed)
        label = f"{spec.describe()} {loop.agent.kind}"
        progress = ProgressLog(sink=self.get_logger().info, bars="lines",
                               every_s=self._params.log_period_s).bar(config.steps, label, unit="steps")
        self.task_run = TaskRun(spec, config, loop, progress, seed=self._params.seed)
        self.state = self.COLLECTING
        self.get_logger().info(f"task {spec.describe()}: {loop.agent.kind} from scratch (seed "
                               f"{task_seed(self._params.seed, spec.index)}), {config.steps} steps, "
                               f"{config.warmup_steps} warm-up")
        # Only at start-up can an observation of this task come before its spec; after a switch an
        # earlier observation belongs to the old task (the simulator publishes the spec first).
        early, self._early_obs = self._early_obs, None
        if first and early is not None:
            self._on_observation_vector(early)

    def _on_observation(self, msg: Float64MultiArray) -> None:
        obs = np.asarray(msg.data, dtype=np.float64)
        if self.state != self.COLLECTING:
            if self.task_run is None:
                self._early_obs = obs
            return
        self._on_observation_vector(obs)

    def _on_observation_vector(self, obs: np.ndarray) -> None:
        run = self.task_run
        try:
            if obs.shape != (run.loop.obs_dim,):
                raise ObservationError(f"observation has {obs.size} values, the task takes {run.loop.obs_dim}",
                                       "wrong_length")
            check_model_input(obs)   # NaN/inf, or beyond the float32 range the agent's networks compute in
        except ObservationError as exc:
            self._counts["bad_observations"] += 1
            self.get_logger().warning(f"ignored an observation ({exc.reason}): {exc}", throttle_duration_sec=1.0)
            return
        if run.awaiting is not None:
            run.pending_obs = obs  # act after the previous action's transition is learned from
            return
        self._act(obs)

    def _act(self, obs: np.ndarray) -> None:
        run = self.task_run
        action = run.loop.act(obs)
        if not np.all(np.isfinite(action)):
            # A diverged agent: never published (the simulator would refuse it and lockstep would wait).
            self._counts["non_finite_actions"] += 1
            self.get_logger().error("the agent's action is not finite: not sent", throttle_duration_sec=1.0)
            return
        run.awaiting = action
        if self._action_pub.get_subscription_count() == 0:
            # Not matched with the simulator's `action` subscription yet: published now, the action
            # would be lost (volatile) and lockstep would wait forever. `_on_poll` sends it once matched.
            self._unsent_action = action
            return
        self._action_pub.publish(common.array_msg(action))

    def _on_transition(self, msg: Float64MultiArray) -> None:
        run = self.task_run
        if self.state != self.COLLECTING:
            self._counts["ignored_transitions"] += 1
            return
        try:
            layout, vector = common.parse_transition(msg)
            if (layout.obs_dim, layout.act_dim) != (run.loop.obs_dim, run.loop.act_dim):
                raise ValueError(f"layout obs {layout.obs_dim}/action {layout.act_dim}, task {run.spec.describe()} "
                                 f"has {run.loop.obs_dim}/{run.loop.act_dim}")
            layout.check_values(vector)   # NaN, float32 overflow, non-integer counters, flags other than 0/1
        except ValueError as exc:
            self._counts["bad_transitions"] += 1
            self.get_logger().warning(f"ignored a bad transition: {exc}", throttle_duration_sec=1.0)
            # If it stood for the answer to our action, the simulator has stepped: waiting for another
            # transition would stall lockstep. The next observation (maybe already here) is answered.
            run.awaiting = None
            self._answer_held(run)
            return
        f = layout.unpack(vector)
        seq = int(f["seq"])
        if run.last_seq >= 0 and seq != run.last_seq + 1:
            run.seq_gaps += 1
            self.get_logger().warning(f"transition seq {seq} after {run.last_seq}: the stream has a gap",
                                   throttle_duration_sec=1.0)
        run.last_seq = seq
        t = Transition(seq, int(f["episode"]), int(f["step"]), f["obs"].copy(), f["action"].copy(), float(f["reward"]),
                       f["next_obs"].copy(), bool(f["terminated"]), bool(f["truncated"]), float("nan"))
        if run.awaiting is None or not np.array_equal(t.action, run.awaiting):
            run.foreign += 1  # someone else drives the simulator too; the stream is still learned from
        run.awaiting = None
        run.loop.observe(t)
        report_step(run.progress, run.loop)
        if run.loop.steps >= run.config.steps:
            self._finish(run)
        else:
            self._answer_held(run)

    def _answer_held(self, run: TaskRun) -> None:
        """Act on the observation that arrived while the previous action's transition was awaited."""
        if run.pending_obs is not None:
            obs, run.pending_obs = run.pending_obs, None
            self._act(obs)

    # ---------------------------------------------------------------------------------------
    # End of a task: evaluate in slices from a timer, save, report, ask for the next task

    def _finish(self, run: TaskRun) -> None:
        run.finished = True
        self.state = self.FINISHING
        run.wall = time.perf_counter() - run.started
        self.get_logger().info(f"task {run.spec.describe()}: {run.loop.steps} steps in {run.wall:.1f} s "
                               f"({run.loop.steps / run.wall:.0f} steps/s, {run.loop.stats.updates} updates); "
                               "evaluating")
        try:
            run.evaluations = reference_evaluations(run.spec, run.loop, run.config)
        except Exception as exc:  # e.g. the env cannot be built: reported, the node keeps running
            self._report(run, None, f"{type(exc).__name__}: {exc}")
            return
        self._finishing.append(run)
        self._eval_timer.reset()

    def _on_evaluate(self) -> None:
        """A slice of the evaluation (EVAL_SLICE_STEPS env steps); at its end build, save and report the dataset.

        Run from a timer on the executor thread, not in a worker thread: torch's intra-op thread
        count is per OS thread (OpenMP), so a new thread ignores `torch.set_num_threads(1)` and
        its default 2-thread team ran this evaluation 15-30x slower on the loaded 2-core machine.
        """
        if not self._finishing:
            self._eval_timer.cancel()
            return
        run = self._finishing[0]
        try:
            for evaluation in run.evaluations:
                if not evaluation.done:
                    evaluation.advance(EVAL_SLICE_STEPS)
                    return
            behavior, random = (e.returns for e in run.evaluations)
            extra = {"transport": "ros2 topics", "node": self.get_fully_qualified_name(),
                     "foreign_transitions": run.foreign, "seq_gaps": run.seq_gaps}
            dataset = finish_dataset(run.spec, run.loop, run.config, run.seed, run.wall,
                                     source="collector node", extra=extra, returns=(behavior, random))
            output_dir = self._params.output_dir
            path = os.path.abspath(save_dataset(dataset, output_dir)) if output_dir else ""
            report = {"task": run.spec.to_dict(), "transitions": len(dataset), "path": path,
                      "behavior_return": dataset.behavior_return, "random_return": dataset.random_return,
                      **{k: dataset.metadata[k] for k in REPORTED_METADATA}}
            error = ""
        except Exception as exc:  # reported; the node keeps running
            report, error = None, f"{type(exc).__name__}: {exc}"
            for evaluation in run.evaluations:
                evaluation.close()
        self._finishing.pop(0)
        self._report(run, report, error)

    def _report(self, run: TaskRun, report: dict[str, Any] | None, error: str) -> None:
        if report is None:
            self._counts["failed_tasks"] += 1
            self.get_logger().error(f"task {run.spec.describe()}: evaluation/saving failed: {error}")
            report = {"task": run.spec.to_dict(), "error": error}
        else:
            self.get_logger().info(f"task {run.spec.describe()} done: {report['transitions']} transitions, "
                                   f"behavior return {report['behavior_return']:.1f}, random return "
                                   f"{report['random_return']:.1f}" + (f" -> {report['path']}" if report["path"]
                                                                       else ""))
        self.reports.append(report)
        self._done_pub.publish(common.json_msg(report))
        if self.task_run is run:
            self.state = self.DONE
            if self._params.max_tasks and len(self.reports) >= self._params.max_tasks:
                self._all_done(f"{len(self.reports)} task(s) collected (max_tasks)")
            elif self._params.request_next_task:
                self._want_next = True

    def _on_poll(self) -> None:
        if self._unsent_action is not None and self._action_pub.get_subscription_count() > 0:
            action, self._unsent_action = self._unsent_action, None
            if self.state == self.COLLECTING and self.task_run.awaiting is action:
                self._action_pub.publish(common.array_msg(action))
        if self._want_next and self._next_future is None:
            if self._next_task.service_is_ready():
                self._want_next = False
                self._next_future = self._next_task.call_async(Trigger.Request())
            else:
                self.get_logger().warning(f"waiting for the service '{self._params.next_task_service}'",
                                       throttle_duration_sec=5.0)
        if self._next_future is not None and self._next_future.done():
            response, self._next_future = self._next_future.result(), None
            if response is None or not response.success:
                self._all_done(f"the simulator has no next task ({response.message if response else 'no answer'})")
            else:
                self.get_logger().info(f"next task requested: {response.message}")

    def _all_done(self, why: str) -> None:
        self._collection_over = True
        self.get_logger().info(f"collection finished: {why}")
        if self._params.exit_when_done:
            self.finished = True

    # ---------------------------------------------------------------------------------------
    # Diagnostics

    def _on_diagnostics(self) -> None:
        now = time.monotonic()
        run = self.task_run
        steps = run.loop.steps if run else 0
        updates = run.loop.stats.updates if run else 0
        last_time, last_steps, last_updates = self._diag_last
        dt = max(now - last_time, 1e-9)
        if steps < last_steps:  # a new task started
            last_steps = last_updates = 0
        self._diag_last = (now, steps, updates)
        values: dict[str, Any] = {"state": self.state, "tasks_done": len(self.reports),
                                  "steps_per_s": f"{(steps - last_steps) / dt:.1f}",
                                  "updates_per_s": f"{(updates - last_updates) / dt:.1f}"}
        if run is not None:
            stats = run.loop.stats
            values |= {"task": run.spec.describe(), "agent": run.loop.agent.kind, "steps": steps,
                       "steps_per_task": run.config.steps, "warming_up": run.loop.warming_up, "updates": updates,
                       "episodes": stats.episodes, "last_episode_return": f"{stats.last_episode_return:.6g}",
                       "foreign_transitions": run.foreign, "seq_gaps": run.seq_gaps,
                       "awaiting_transition": run.awaiting is not None}
        values |= self._counts
        level = 1 if any(self._counts[k] for k in ("bad_observations", "bad_transitions", "failed_tasks")) else 0
        if self._counts["non_finite_actions"]:
            level = 2   # the agent diverged: nothing more will be sent for this task
        self._diag_pub.publish(common.diagnostic_status(self, self.state, values, level))

    def destroy_node(self) -> None:
        for run in getattr(self, "_finishing", []):
            for evaluation in run.evaluations:
                evaluation.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Init, spin until SIGINT/SIGTERM (or the last task with exit_when_done), shut down cleanly.

    Exit 1 on an invalid start-up configuration (-p / --params-file) or when a task failed.
    """
    return common.run_node("collector", CollectorNode, (ConfigError, TaskSpecError), 1,
                           args=args, keep_spinning=lambda node: not node.finished,
                           exit_code=lambda node: 0 if node is None or not node._counts["failed_tasks"] else 1)


if __name__ == "__main__":
    sys.exit(main())
