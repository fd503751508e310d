"""The collector node's parameters and its lockstep bookkeeping, ROS-free: `CollectorParams` (declared by
ros/nodes/collector.py; its table in docs/interfaces.md is generated from it), `check_params` (the
collection profile with the node's overrides) and `LockstepCollection`, which decides what each task
spec, observation and transition means for the agent: act, hold the observation until the previous
action's transition is in, learn, finish, evaluate in slices and report. The node turns messages into
these calls and sends what they return.

`log` is the node's logger (info / warning / error, with rclpy's `throttle_duration_sec`).
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any

import numpy as np

from cugro_ros.core.agents import AgentLoop, agent_kinds
from cugro_ros.core.finite import ObservationError, check_model_input
from cugro_ros.core.parameter_spec import param
from cugro_ros.core.progress import LineBar, ProgressLog
from cugro_ros.core.simulation import Transition
from cugro_ros.core.tasks import TaskSpec
from cugro_ros.core.transition import TransitionLayout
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

EVAL_SLICE_STEPS = 50  # env steps per evaluation slice (a few ms: the node's executor stays responsive)
REPORTED_METADATA = ("agent", "updates", "seed", "agent_seed", "wall_time_s", "foreign_transitions", "steps_per_s",
                     "warmup_steps_per_s", "learning_steps_per_s")
_NEXT_TASK = " (applies from the next task)"


@dataclasses.dataclass(frozen=True)
class CollectorParams:
    profile: str = param("cpu", "collection profile: a name (config/collect_<name>.yaml: test, demo, cpu, paper) "
                         "or a YAML path" + _NEXT_TASK)
    agent: str = param("", "'' (the profile's), auto (td3 for halfcheetah_vel, sac otherwise), sac, td3, the "
                       "seed-002 agents dqn / q_learning / sarsa (discrete: the two ends of a 1-D action range) and "
                       "ac / ppo / trpo, or pid / hysteresis (pump_turbine: its calibrated controllers with "
                       "exploration noise)" + _NEXT_TASK, choices=("", "auto", *agent_kinds()))
    steps_per_task: int = param(0, "env steps (= dataset size) per task; 0: the profile's" + _NEXT_TASK,
                                bounds=(0, 10**9))
    warmup_steps: int = param(-1, "uniform-random steps before updates start; -1: the profile's" + _NEXT_TASK,
                              bounds=(-1, 10**9))
    seed: int = param(0, "base seed: the agent of task k is seeded with seed + 100000 k; give the simulator the "
                      "same seed to reproduce `cugro collect --seed`" + _NEXT_TASK, bounds=(0, 2**31 - 1))
    output_dir: str = param("", "directory for one dataset file per task; '': do not save")
    request_next_task: bool = param(True, "after a task, call the simulator's next_task service")
    next_task_service: str = param("simulator/next_task", "the simulator's std_srvs/Trigger next-task service",
                                   read_only=True)
    max_tasks: int = param(0, "stop after this many tasks; 0: until the simulator has no next task",
                           bounds=(0, 10**6))
    exit_when_done: bool = param(False, "exit the node after the last task")
    diagnostics_period_s: float = param(1.0, "seconds between /diagnostics reports", bounds=(0.01, 3600.0),
                                        read_only=True)
    log_period_s: float = param(10.0, "seconds between progress log lines (steps/s, return, ETA)",
                                bounds=(0.1, 3600.0))
    io_mapping: str = param("", "collect on a robot: the mapping file of its standard topics (docs/mapping.md; "
                            "a reward is required); the agent acts on them and learns from the transitions they "
                            "make; '': lockstep with the simulator node", read_only=True)
    task_file: str = param("", "with io_mapping: the task file whose task the robot performs (a robot family)",
                           read_only=True)
    task_index: int = param(0, "with io_mapping: which task of task_file", bounds=(0, 10_000), read_only=True)


def check_params(p: CollectorParams, changed: frozenset[str] = frozenset()) -> CollectConfig:
    """The collection profile with the node's overrides; ConfigError naming the parameter."""
    try:
        config = load_profile(p.profile)
    except ConfigError as exc:
        raise ConfigError(f"profile: {exc}") from None
    config = config.replace(steps=p.steps_per_task or None, agent=p.agent or None,
                            warmup_steps=None if p.warmup_steps < 0 else p.warmup_steps)
    if p.io_mapping:
        robot_task(p)                     # the mapping and the task fit, or the start is refused here
    elif p.task_file or p.task_index:
        raise ConfigError("task_file and task_index apply with io_mapping only (the simulator names the tasks)")
    return config


def robot_task(p: CollectorParams):
    """(mapping, spec) of a robot collection; ConfigError naming the parameter."""
    from cugro_ros.runs.robot_recorder import load_robot_task

    return load_robot_task(p.io_mapping, p.task_file, p.task_index)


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
    error: str = ""                          # why its evaluation could not start


class LockstepCollection:
    IDLE, COLLECTING, FINISHING, DONE = "waiting for a task", "collecting", "evaluating", "done"

    def __init__(self, log: Any):
        self.log = log
        self.state = self.IDLE
        self.task_run: TaskRun | None = None
        self.reports: list[dict[str, Any]] = []   # one per finished task, as published on ~/done
        self.finishing: list[TaskRun] = []        # finished tasks whose evaluation is under way
        self.early_obs: np.ndarray | None = None  # an observation that came before the first task spec
        self.want_next = False                    # the simulator's next task is to be requested
        self.over = False                         # no task will come any more
        self.counts = {"bad_tasks": 0, "bad_observations": 0, "bad_transitions": 0, "ignored_transitions": 0,
                       "abandoned_tasks": 0, "failed_tasks": 0, "task_restarts": 0, "non_finite_actions": 0}
        self._diag_last = (time.monotonic(), 0, 0)

    def on_task(self, spec: TaskSpec, config: CollectConfig, params: CollectorParams) -> np.ndarray | None:
        """A task spec arrived; the observation to act on now (one that came before the first spec)."""
        run = self.task_run
        if run is not None and spec == run.spec:
            # DDS delivers a sample once per reader: the same spec again is the simulator restarting the
            # task (`~/reset`, a restart parameter, a new simulator). It dropped the action in flight, so
            # nothing is awaited any more; the agent and its buffer carry on.
            if self.state == self.COLLECTING:
                run.awaiting = run.pending_obs = None
                run.last_seq = -1
                self.counts["task_restarts"] += 1
                self.log.info(f"task {spec.describe()} restarted by the simulator: the stream starts again, the "
                              "agent carries on")
            return None
        if self.state == self.COLLECTING:
            self.counts["abandoned_tasks"] += 1
            self.log.warning(f"task switched to {spec.describe()} after {run.loop.steps} of {run.config.steps} "
                             f"steps of {run.spec.describe()}: abandoned")
        loop = build_loop_for(spec, config, params.seed)
        progress = ProgressLog(sink=self.log.info, bars="lines", every_s=params.log_period_s).bar(
            config.steps, f"{spec.describe()} {loop.agent.kind}", unit="steps")
        self.task_run = TaskRun(spec, config, loop, progress, seed=params.seed)
        self.state = self.COLLECTING
        self.log.info(f"task {spec.describe()}: {loop.agent.kind} from scratch (seed "
                      f"{task_seed(params.seed, spec.index)}), {config.steps} steps, {config.warmup_steps} warm-up")
        # Only at start-up can an observation of this task come before its spec; after a switch an
        # earlier observation belongs to the old task (the simulator publishes the spec first).
        early, self.early_obs = self.early_obs, None
        return self.on_observation(early) if run is None and early is not None else None

    def on_observation(self, obs: np.ndarray) -> np.ndarray | None:
        """The observation to act on now: None while the previous action's transition is awaited (it is
        held until then), for a bad one, or outside a task."""
        if self.state != self.COLLECTING:
            if self.task_run is None:
                self.early_obs = obs
            return None
        run = self.task_run
        try:
            if obs.shape != (run.loop.obs_dim,):
                raise ObservationError(f"observation has {obs.size} values, the task takes {run.loop.obs_dim}",
                                       "wrong_length")
            check_model_input(obs)   # NaN/inf, or beyond the float32 range the agent's networks compute in
        except ObservationError as exc:
            self.counts["bad_observations"] += 1
            self.log.warning(f"ignored an observation ({exc.reason}): {exc}", throttle_duration_sec=1.0)
            return None
        if run.awaiting is not None:
            run.pending_obs = obs  # act after the previous action's transition is learned from
            return None
        return obs

    def act(self, obs: np.ndarray) -> np.ndarray | None:
        """The agent's action, now awaited; None (counted) when it is not finite: a diverged agent's action is
        never sent (the simulator would refuse it and lockstep would wait)."""
        run = self.task_run
        action = run.loop.act(obs)
        if not np.all(np.isfinite(action)):
            self.counts["non_finite_actions"] += 1
            self.log.error("the agent's action is not finite: not sent", throttle_duration_sec=1.0)
            return None
        run.awaiting = action
        return action

    def on_transition(self, layout: TransitionLayout | ValueError, vector: np.ndarray | None) -> np.ndarray | None:
        """A transition (its layout and values, or why it could not be parsed) learned from; the held
        observation to act on now. A task's last one finishes it (`finish`)."""
        run = self.task_run
        if self.state != self.COLLECTING:
            self.counts["ignored_transitions"] += 1
            return None
        try:
            if isinstance(layout, ValueError):
                raise layout
            if (layout.obs_dim, layout.act_dim) != (run.loop.obs_dim, run.loop.act_dim):
                raise ValueError(f"layout obs {layout.obs_dim}/action {layout.act_dim}, task {run.spec.describe()} "
                                 f"has {run.loop.obs_dim}/{run.loop.act_dim}")
            layout.check_values(vector)   # NaN, float32 overflow, non-integer counters, flags other than 0/1
        except ValueError as exc:
            self.counts["bad_transitions"] += 1
            self.log.warning(f"ignored a bad transition: {exc}", throttle_duration_sec=1.0)
            # If it stood for the answer to our action, the simulator has stepped: waiting for another
            # transition would stall lockstep. The next observation (maybe already here) is answered.
            run.awaiting = None
            return self._held(run)
        f = layout.unpack(vector)
        seq = int(f["seq"])
        if run.last_seq >= 0 and seq != run.last_seq + 1:
            run.seq_gaps += 1
            self.log.warning(f"transition seq {seq} after {run.last_seq}: the stream has a gap",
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
            self.finish(run)
            return None
        return self._held(run)

    @staticmethod
    def _held(run: TaskRun) -> np.ndarray | None:
        obs, run.pending_obs = run.pending_obs, None
        return obs

    # End of a task: evaluate in slices, save, report, ask for the next task

    def finish(self, run: TaskRun) -> None:
        """The task's last transition is in: its evaluation joins `finishing` (`evaluate_slice`)."""
        run.finished = True
        self.state = self.FINISHING
        run.wall = time.perf_counter() - run.started
        self.log.info(f"task {run.spec.describe()}: {run.loop.steps} steps in {run.wall:.1f} s "
                      f"({run.loop.steps / run.wall:.0f} steps/s, {run.loop.stats.updates} updates); evaluating")
        try:
            run.evaluations = reference_evaluations(run.spec, run.loop, run.config)
        except Exception as exc:  # e.g. the env cannot be built: reported, the node keeps running
            run.error = f"{type(exc).__name__}: {exc}"
        self.finishing.append(run)

    def evaluate_slice(self, extra: dict[str, Any], output_dir: str) -> tuple[TaskRun, dict[str, Any]] | None:
        """EVAL_SLICE_STEPS env steps of the first finishing task's evaluation; at its end (task, report):
        the dataset built and saved (`output_dir`: '' saves nothing). A failure is reported as one."""
        run = self.finishing[0]
        try:
            if run.error:
                raise RuntimeError(run.error)
            for evaluation in run.evaluations:
                if not evaluation.done:
                    evaluation.advance(EVAL_SLICE_STEPS)
                    return None
            behavior, random = (e.returns for e in run.evaluations)
            extra = {**extra, "foreign_transitions": run.foreign, "seq_gaps": run.seq_gaps}
            dataset = finish_dataset(run.spec, run.loop, run.config, run.seed, run.wall, source="collector node",
                                     extra=extra, returns=(behavior, random))
            path = os.path.abspath(save_dataset(dataset, output_dir)) if output_dir else ""
            report = {"task": run.spec.to_dict(), "transitions": len(dataset), "path": path,
                      "behavior_return": dataset.behavior_return, "random_return": dataset.random_return,
                      **{k: dataset.metadata[k] for k in REPORTED_METADATA}}
        except Exception as exc:  # reported; the node keeps running
            self.close_evaluations(run)
            self.finishing.pop(0)
            return run, self.failed(run, run.error or f"{type(exc).__name__}: {exc}")
        self.finishing.pop(0)
        self.log.info(f"task {run.spec.describe()} done: {report['transitions']} transitions, behavior return "
                      f"{report['behavior_return']:.1f}, random return {report['random_return']:.1f}"
                      + (f" -> {report['path']}" if report["path"] else ""))
        return run, report

    def failed(self, run: TaskRun, error: str) -> dict[str, Any]:
        self.counts["failed_tasks"] += 1
        self.log.error(f"task {run.spec.describe()}: evaluation/saving failed: {error}")
        return {"task": run.spec.to_dict(), "error": error}

    def reported(self, run: TaskRun, report: dict[str, Any], params: CollectorParams) -> None:
        """The task's report is out: the collection is over (max_tasks) or wants the next task."""
        self.reports.append(report)
        if self.task_run is run:
            self.state = self.DONE
            if params.max_tasks and len(self.reports) >= params.max_tasks:
                self.end(f"{len(self.reports)} task(s) collected (max_tasks)")
            elif params.request_next_task:
                self.want_next = True

    def end(self, why: str) -> None:
        self.over = True
        self.log.info(f"collection finished: {why}")

    @staticmethod
    def close_evaluations(run: TaskRun) -> None:
        for evaluation in run.evaluations:
            evaluation.close()

    def report(self, now: float) -> tuple[str, int, dict[str, Any]]:
        """(message, level, values) of a /diagnostics status; rates since the previous report."""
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
        values |= self.counts
        level = 1 if any(self.counts[k] for k in ("bad_observations", "bad_transitions", "failed_tasks")) else 0
        if self.counts["non_finite_actions"]:
            level = 2   # the agent diverged: nothing more will be sent for this task
        return self.state, level, values
