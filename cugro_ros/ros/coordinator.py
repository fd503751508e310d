"""The coordinator of `cugro pipeline`: the nodes as separate processes, the continual sequence over ROS.

It starts the installed executables (install/cugro_ros/lib/cugro_ros/<exe>, as `ros2 run` does) with
the profile's parameter file, the same one launch/continual.launch.py passes:

    /simulator, /collector, /recorder, /learner      collection -> dataset files -> checkpoints
    /eval/simulator, /eval/policy                    closed-loop evaluation (policy: checkpoint:=/checkpoint)

and then only watches and drives topics and services:

1. the collector gathers task k through /simulator, the recorder writes it, and at the switch to
   task k+1 (the collector calls /simulator/next_task) the recorder finishes the file (on the
   collector's report, `finish_on_report`) and announces it on /dataset; the learner learns it
   (while task k+1 is being collected) and announces /checkpoint; the policy node hot-reloads it;
2. after the last task's report the recorder is stopped (SIGINT finishes a file still open) and the
   learner is asked for every file on /learner/learn;
3. for each checkpoint k, once /eval/policy/active shows it in service (reloads held meanwhile via
   /eval/policy/hold), every task j <= k runs `eval_episodes` episodes through /eval/simulator
   (task_index := j restarts it, so episode e is reset with seed + e as in `cugro evaluate`), and
   the returns arrive on /eval/episode_return. Each row of the score matrix is printed as it comes.

Every name is relative to the pipeline's namespace (`cugro pipeline --namespace robot1`: /robot1/dataset,
/robot1/eval/policy, ..., and /robot1/clock, /robot1/diagnostics), so pipelines in one ROS domain share
nothing; the nodes then read RUN/params.yaml, the profile with its sections moved under the namespace.

At the end (or on Ctrl-C, with what is there) it writes RUN/results.json and the PNG plots and
stops the nodes in order (producers first, the recorder after them so its file is complete), each
with SIGINT, so every finished dataset and checkpoint is kept.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool

from cugro_ros.core.cugro.manifest import read_manifest
from cugro_ros.core.finite import finite_or_none
from cugro_ros.core.metrics import Metrics
from cugro_ros.ros import common
from cugro_ros.ros.node_processes import NodeProcess, child_env
from cugro_ros.runs.pipeline_profile import PipelineProfile, ScoreBoard
from cugro_ros.runs.topology import NODES, namespaced_parameters, pipeline_namespace, ros_arguments, stop_groups

HISTORY_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                         history=HistoryPolicy.KEEP_LAST)
REQUEST_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE,
                         history=HistoryPolicy.KEEP_LAST)
DIAG_NAMES = {"/collector": "collector", "/recorder": "recorder", "/policy": "policy", "/eval/policy": "policy",
              "/learner": "learner"}   # a status's name (the node's fully qualified name) below the namespace


class PipelineError(RuntimeError):
    """The pipeline cannot go on; the message says what failed and where its log is."""


class Interrupted(Exception):
    """Ctrl-C / SIGTERM."""


def params_file(profile: PipelineProfile, run: Path, namespace: str = "") -> Path:
    """The parameter file the nodes get: the profile itself, or in a namespace RUN/params.yaml (its sections
    under the namespace, as launch's `namespace` argument writes it too; or the edited profile, e.g. `--task-file`)."""
    if not pipeline_namespace(namespace) and not profile.edited:
        return profile.path
    path = run / "params.yaml"
    data = namespaced_parameters(profile.data, namespace) if pipeline_namespace(namespace) else profile.data
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def node_processes(profile: PipelineProfile, run: Path, namespace: str = "",
                   use_sim_time: bool = False) -> dict[str, NodeProcess]:
    """The topology's nodes (runs/topology.py) with the profile and this run's directories."""
    dirs = {"checkpoints": str(run / "checkpoints"), "datasets": str(run / "datasets")}
    params = str(params_file(profile, run, namespace))
    return {node.key: NodeProcess(node.key, node.executable,
                                  ros_arguments(node, params, dirs, namespace, use_sim_time),
                                  run / "logs" / f"{node.key}.log") for node in NODES}


# --------------------------------------------------------------------------------------------
# The coordinator node


def _duration(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 60}:{seconds % 60:02d}" if seconds >= 60 else f"{seconds}s"


class PipelineRun(Node):
    def __init__(self, profile: PipelineProfile, run_dir: Path, num_tasks: int, method: str,
                 print_fn: Callable[[str], None] = print, namespace: str = "", use_sim_time: bool = False,
                 **node_kwargs: Any):
        self.namespace = pipeline_namespace(namespace)
        super().__init__("pipeline", namespace=self.namespace or "/", **node_kwargs)
        self.profile, self.run_dir, self.num_tasks = profile, run_dir, num_tasks
        self.settings = profile.settings
        self.print = print_fn
        self.processes = node_processes(profile, run_dir, self.namespace, use_sim_time)
        self.eval_seed = int(profile.params("eval_simulator").get("seed", 0))
        self.board = ScoreBoard(method, num_tasks)
        # each score-matrix row as TensorBoard scalars (the learner writes its losses under checkpoints/tensorboard)
        self.metrics = Metrics.open(run_dir / "tensorboard") if self.settings.tensorboard else Metrics.off()
        self.started = time.monotonic()
        self.timeline: list[dict[str, Any]] = []
        self.datasets: list[dict[str, Any]] = []
        self.checkpoints: list[dict[str, Any]] = []
        self.policy_active: list[dict[str, Any]] = []
        self.collector_reports: list[dict[str, Any]] = []
        self.eval_returns: list[list[float]] = []
        self.learner_progress: dict[str, Any] = {}
        self.diagnostics: dict[str, dict[str, str]] = {}
        self.stop_requested = False
        self.eval_state = ""
        self._recorder_stop_at: float | None = None
        self._final_requested = False
        self._last_status = 0.0
        self._last_change = time.monotonic()
        self._progress_token: tuple = ()
        self._rate_mark = (time.monotonic(), 0, 0)   # (time, collector steps, task) at the last status line

        # relative names: in the pipeline's namespace (the nodes' /diagnostics is remapped there when it has one)
        self.create_subscription(String, "dataset", self._on_dataset, HISTORY_QOS)
        self.create_subscription(String, "checkpoint", self._on_checkpoint, HISTORY_QOS)
        self.create_subscription(String, "eval/policy/active", self._on_active, HISTORY_QOS)
        self.create_subscription(String, "collector/done", self._on_collector_done, HISTORY_QOS)
        self.create_subscription(String, "learner/progress", self._on_learner_progress, 10)
        self.create_subscription(Float64MultiArray, "eval/episode_return",
                                 lambda m: self.eval_returns.append(list(m.data)), common.STREAM_QOS)
        self.create_subscription(DiagnosticArray, "diagnostics", self._on_diagnostics, 50)
        self.learn_pub = self.create_publisher(String, "learner/learn", REQUEST_QOS)
        self.pause_client = self.create_client(SetBool, "eval/simulator/pause")
        self.hold_client = self.create_client(SetBool, "eval/policy/hold")
        self.sim_params = self.create_client(SetParameters, "eval/simulator/set_parameters")
        self.policy_params = self.create_client(SetParameters, "eval/policy/set_parameters")
        self.executor_ = SingleThreadedExecutor(context=self.context)
        self.executor_.add_node(self)

    # ---------------------------------------------------------------------------------------
    # Subscriptions

    def event(self, what: str, **details: Any) -> None:
        self.timeline.append({"t_s": round(time.monotonic() - self.started, 3), "event": what, **details})

    def _on_dataset(self, msg: String) -> None:
        info = json.loads(msg.data)
        if all(d["path"] != info.get("path") for d in self.datasets):
            self.datasets.append(info)
            self.event("dataset", path=info.get("path"), task=info.get("task_spec", {}).get("index"),
                       transitions=info.get("transitions"))
            self.print(f"[{self.clock()}] dataset of task {info.get('task_spec', {}).get('index')}: "
                       f"{info.get('transitions')} transitions -> {info.get('path')}")

    def _on_checkpoint(self, msg: String) -> None:
        info = json.loads(msg.data)
        if all(c["path"] != info.get("path") for c in self.checkpoints):
            self.checkpoints.append(info)
            self.event("checkpoint", path=info.get("path"), position=info.get("position"))
            self.print(f"[{self.clock()}] checkpoint of task {info.get('position')}: {info.get('path')}")

    def _on_active(self, msg: String) -> None:
        info = json.loads(msg.data)
        self.policy_active.append(info)
        self.event("policy_active", path=info.get("checkpoint"), source=info.get("source"))

    def _on_collector_done(self, msg: String) -> None:
        report = json.loads(msg.data)
        self.collector_reports.append(report)
        spec = report.get("task", {})
        self.event("collected", task=spec.get("index"), transitions=report.get("transitions"))
        self.print(f"[{self.clock()}] collected task {spec.get('index')}: {report.get('transitions')} transitions, "
                   f"behavior return {finite_or_none(report.get('behavior_return'))}, random return "
                   f"{finite_or_none(report.get('random_return'))}")

    def _on_learner_progress(self, msg: String) -> None:
        self.learner_progress = json.loads(msg.data)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            name = status.name
            key = DIAG_NAMES.get(name[len(self.namespace):]) if name.startswith(self.namespace + "/") else None
            if key:
                self.diagnostics[key] = {kv.key: kv.value for kv in status.values} | {"_message": status.message}

    # ---------------------------------------------------------------------------------------
    # Waiting, watching, reporting

    def clock(self) -> str:
        return _duration(time.monotonic() - self.started)

    def wait_for(self, condition: Callable[[], bool], what: str, timeout_s: float | None = None) -> None:
        """Spin until `condition()`; watch the nodes meanwhile. Raises PipelineError / Interrupted."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not condition():
            if self.stop_requested:
                raise Interrupted()
            if deadline is not None and time.monotonic() > deadline:
                raise PipelineError(f"timed out after {timeout_s:.0f} s waiting for {what}")
            self.executor_.spin_once(timeout_sec=0.02)
            self.watch(what)

    def call(self, client, request, what: str, timeout_s: float = 30.0):
        self.wait_for(client.service_is_ready, f"the service {client.srv_name}", timeout_s)
        future = client.call_async(request)
        self.wait_for(future.done, what, timeout_s)
        return future.result()

    def set_param(self, client, name: str, value: Any) -> None:
        kind, field = (ParameterType.PARAMETER_INTEGER, "integer_value") if isinstance(value, int) else \
            (ParameterType.PARAMETER_STRING, "string_value")
        request = SetParameters.Request(parameters=[ParameterMsg(name=name, value=ParameterValue(
            type=kind, **{field: value}))])
        result = self.call(client, request, f"setting {name}")
        if not result.results[0].successful:
            raise PipelineError(f"{client.srv_name} refused {name}={value!r}: {result.results[0].reason}")

    def watch(self, what: str) -> None:
        """Child processes alive, the last task's recording finished, progress printed, stalls caught."""
        for proc in self.processes.values():
            if proc.name == "collector" and len(self.collector_reports) >= self.num_tasks \
                    and proc.proc is not None and proc.proc.poll() == 0:
                continue   # exit_when_done: it is finished
            if proc.proc is not None and not proc.alive and not proc.stopping:
                raise PipelineError(f"node '{proc.name}' exited with code {proc.proc.returncode} while waiting for "
                                    f"{what}; its log {proc.log} ends with:\n{proc.tail()}")
        self._finish_collection()
        now = time.monotonic()
        token = (self.diagnostics.get("collector", {}).get("steps"), len(self.collector_reports),
                 self.diagnostics.get("recorder", {}).get("written"), self.learner_progress.get("step"),
                 self.learner_progress.get("phase"), self.learner_progress.get("learned"), len(self.eval_returns),
                 len(self.checkpoints), len(self.datasets), self.eval_state)
        if token != self._progress_token:
            self._progress_token, self._last_change = token, now
        elif now - self._last_change > self.settings.stall_timeout_s:
            raise PipelineError(f"nothing progressed for {self.settings.stall_timeout_s:.0f} s while waiting for "
                                f"{what}; see the node logs in {self.run_dir / 'logs'}")
        if now - self._last_status >= self.settings.status_period_s:
            self._last_status = now
            self.print(f"[{self.clock()}] {self.status_line()}")

    def status_line(self) -> str:
        parts = []
        c = self.diagnostics.get("collector", {})
        collected = len(self.collector_reports)
        if collected < self.num_tasks and c:
            steps, total = int(c.get("steps", 0) or 0), int(c.get("steps_per_task", 0) or 0)
            now, (then, before, task) = time.monotonic(), self._rate_mark
            # steps/s over the status period (the collector's own figure is a 1 s window)
            rate = (steps - before) / (now - then) if task == collected and steps >= before and now > then \
                else float(c.get("steps_per_s", 0) or 0)
            self._rate_mark = (now, steps, collected)
            eta = f", ETA {_duration((total - steps) / rate)}" if rate > 0 and total > steps else ""
            parts.append(f"collect task {collected}/{self.num_tasks}: {steps}/{total} steps ({rate:.0f}/s{eta})")
        else:
            parts.append(f"collected {collected}/{self.num_tasks}")
        lp = self.learner_progress
        if lp.get("state") == "learning":
            loss = f", loss {lp['loss']:.3f}" if isinstance(lp.get("loss"), (int, float)) else ""
            eta = f", ETA {_duration(lp.get('eta_s'))}" if lp.get("eta_s") is not None else ""
            steps = f" {lp.get('step')}/{lp.get('total')}" if lp.get("total") else ""
            parts.append(f"learn task {lp.get('position')}: {lp.get('phase', 'starting')}{steps}{loss}{eta}")
        else:
            parts.append(f"learned {lp.get('learned', 0)}/{self.num_tasks}")
        parts.append(self.eval_state or f"evaluated {len(self.board.rows)}/{self.num_tasks}")
        return " | ".join(parts)

    def _finish_collection(self) -> None:
        """After the last task's report: stop the recorder (its file is finished) and ask for that file."""
        if self._final_requested or len(self.collector_reports) < self.num_tasks:
            return
        recorder = self.processes["recorder"]
        now = time.monotonic()
        if self._recorder_stop_at is None:
            self._recorder_stop_at = now + self.settings.final_returns_wait_s   # the report reaches the recorder too
            return
        if now < self._recorder_stop_at:
            return
        if recorder.alive and not recorder.stopping:
            self.print(f"[{self.clock()}] all {self.num_tasks} tasks collected: stopping the recorder to finish "
                       "the last file")
            recorder.interrupt()
            return
        if recorder.alive:
            return
        self._final_requested = True
        code = recorder.proc.returncode
        if code != 0:
            raise PipelineError(f"the recorder exited with code {code}; its log {recorder.log} ends with:\n"
                                f"{recorder.tail()}")
        files = sorted((self.run_dir / "datasets").glob("*.mcap"))
        for path in files:
            self.learn_pub.publish(String(data=json.dumps({"paths": [str(path)]})))
        self.event("final_request", files=[str(p) for p in files])

    # ---------------------------------------------------------------------------------------
    # The sequence

    def _start(self, name: str, env: dict[str, str]) -> None:
        try:
            self.processes[name].start(env)
        except FileNotFoundError as exc:
            raise PipelineError(str(exc)) from None
        self.event("started", node=name, pid=self.processes[name].proc.pid)

    def start_nodes(self) -> None:
        env = child_env()
        first = [n.key for n in NODES if not n.starts_last]
        for name in first:
            self._start(name, env)
        self.print(f"[{self.clock()}] started {', '.join(first)} (logs in {self.run_dir / 'logs'})")
        timeout = self.settings.node_start_timeout_s
        for client in (self.pause_client, self.hold_client, self.sim_params, self.policy_params):
            self.wait_for(client.service_is_ready, f"the service {client.srv_name}", timeout)
        self.call(self.pause_client, SetBool.Request(data=True), "pausing the evaluation simulator")
        # The recorder must hear the first transition; the learner only needs to be up (announcements are latched).
        self.wait_for(lambda: self.count_subscribers("transition") >= 1 and bool(self.learner_progress),
                      "the recorder and the learner", timeout)
        for node in NODES:
            if node.starts_last:
                self._start(node.key, env)
        self.print(f"[{self.clock()}] nodes ready; collector started")

    def run(self) -> None:
        self.start_nodes()
        for position in range(self.num_tasks):
            self.wait_for(lambda position=position: len(self.checkpoints) > position,
                          f"the checkpoint of task {position}")
            self.evaluate(position, self.checkpoints[position])

    def evaluate(self, position: int, announcement: dict[str, Any]) -> None:
        """Row `position`: every task j <= position through /eval/simulator and /eval/policy."""
        path = str(announcement["path"])
        manifest = read_manifest(path)
        references = [(float(t["random_return"]), float(t["behavior_return"])) for t in manifest["tasks"]]

        def active() -> str:
            return self.policy_active[-1].get("checkpoint", "") if self.policy_active else ""

        # Let the announcement load first, then hold: holding first would park an announcement that the
        # policy node had not yet received, and the row would be served through the parameter fallback.
        try:
            self.wait_for(lambda: active() == path, f"the policy node to serve {path}", 10.0)
        except PipelineError:
            pass
        self.call(self.hold_client, SetBool.Request(data=True), "holding policy reloads")
        if active() != path:   # a newer one came in service first, or the load failed: load this one by name
            self.set_param(self.policy_params, "checkpoint", path)
            self.wait_for(lambda: active() == path, f"the policy node to serve {path}", 60.0)
        served = self.policy_active[-1]
        self.event("eval_start", position=position, checkpoint=path)
        episodes, returns, seconds = self.settings.eval_episodes, [], []
        for task in range(position + 1):
            self.eval_state = f"eval after task {position}: task {task}"
            start = time.monotonic()
            self.set_param(self.sim_params, "task_index", task)     # restarts the task: episode e uses seed + e
            self.eval_returns = []
            self.call(self.pause_client, SetBool.Request(data=False), "starting the evaluation")
            self.wait_for(lambda: len(self.eval_returns) >= episodes, f"{episodes} evaluation episodes of task {task}")
            self.call(self.pause_client, SetBool.Request(data=True), "pausing the evaluation")
            got = self.eval_returns[:episodes]
            if [int(e[0]) for e in got] != list(range(episodes)):
                raise PipelineError(f"evaluation episodes of task {task} arrived as {[int(e[0]) for e in got]}")
            returns.append([e[1] for e in got])
            seconds.append(round(time.monotonic() - start, 3))
        if active() != path:
            raise PipelineError(f"the policy switched from {path} to {active()} during the evaluation")
        self.call(self.hold_client, SetBool.Request(data=False), "releasing policy reloads")
        self.eval_state = ""
        row = self.board.add_row(position, list(range(position + 1)), returns, references, seconds,
                                 {"checkpoint": path, "policy_checkpoint": served.get("checkpoint"),
                                  "policy_source": served.get("source"), "episodes": episodes,
                                  "seed": self.eval_seed})
        self.event("eval_done", position=position, seconds=sum(seconds))
        for j, (ret, score) in enumerate(zip(row["returns"], row["scores"], strict=True)):   # a row per step
            self.metrics.scalar(f"eval/task_{j:02d}/return", ret, position)
            if score is not None:
                self.metrics.scalar(f"eval/task_{j:02d}/score", score, position)
        self.metrics.flush()
        shown = " ".join(f"{r:.1f}" for r in row["returns"])
        self.print(f"[{self.clock()}] evaluated checkpoint {position} over topics ({episodes} episodes per task, "
                   f"{sum(seconds):.1f} s): returns {shown}\n{self.board.format()}")

    # ---------------------------------------------------------------------------------------
    # Results and shutdown

    def results(self) -> dict[str, Any] | None:
        if not self.board.rows:
            return None
        last = max(self.board.rows)
        manifest = read_manifest(self.board.rows[last]["checkpoint"])
        specs = [t["spec"] for t in manifest["tasks"]]
        datasets = [{"task": d.get("task_spec"), "path": d.get("path"), "transitions": d.get("transitions"),
                     "behavior_return": d.get("behavior_return"), "random_return": d.get("random_return")}
                    for d in self.datasets]
        extra = {"pipeline": {
            "profile": str(self.profile.path), "run_dir": str(self.run_dir), "transport": "ros2 topics (Fast DDS)",
            "namespace": self.namespace or "/",
            "wall_seconds": round(time.monotonic() - self.started, 1), "complete": len(self.board.rows) ==
            self.num_tasks, "eval_episodes": self.settings.eval_episodes, "eval_seed": self.eval_seed,
            "timeline": self.timeline, "policy_switches": self.policy_active,
            "collector_reports": self.collector_reports,
            "logs": {name: str(p.log) for name, p in self.processes.items()}}}
        return self.board.document(specs[:self.num_tasks], datasets, manifest["config"],
                                   self.settings.eval_episodes, self.eval_seed, manifest.get("history", []),
                                   [c["path"] for c in self.checkpoints], extra)

    def write_results(self) -> list[Path]:
        from cugro_ros.core.evaluation.report import format_table, plot_results, write_json

        doc = self.results()
        if doc is None:
            return []
        paths = [write_json(self.run_dir / "results.json", doc)]
        try:
            paths += plot_results(doc, self.run_dir)
        except Exception as exc:  # a plot must not lose the results
            self.print(f"plots failed: {exc}")
        self.print(format_table(doc))
        return paths

    def stop_nodes(self) -> None:
        """SIGINT in order: producers, then the recorder (it finishes its file), then the rest."""
        timeout = self.settings.stop_timeout_s
        for group in stop_groups():
            procs = [self.processes[node.key] for node in group]
            for proc in procs:
                proc.interrupt()
            for proc in procs:
                code = proc.wait(timeout)
                if code not in (None, 0):
                    self.print(f"node '{proc.name}' exited with code {code} (log: {proc.log})")

    def destroy_node(self) -> None:
        self.metrics.close()
        self.executor_.shutdown()
        super().destroy_node()


def _say_from_signal_handler(text: str) -> None:
    """A line on stdout from a signal handler. Straight to the file descriptor: a print() there, while the
    main thread was inside a print of its own, raises "reentrant call inside BufferedWriter" (the handler
    runs on that thread, between two of its bytecodes)."""
    try:
        os.write(sys.stdout.fileno(), (text + "\n").encode())
    except (OSError, ValueError):   # no descriptor (a captured stdout): print, and drop the line on a clash
        try:
            print(text, flush=True)
        except RuntimeError:
            pass


def run_pipeline(profile: PipelineProfile, run_dir: Path, num_tasks: int, method: str, namespace: str = "",
                 use_sim_time: bool = False) -> tuple[int, list[Path], str]:
    """`cugro pipeline` once the profile is read: init rclpy, run the coordinator until every task is
    learned and evaluated (or Ctrl-C / an error), write the results, stop the nodes, shut down.
    Returns (exit code, files written, wall time as shown).
    Call `env.isolate_ros_env()` before rclpy is first imported."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = PipelineRun(profile, run_dir, num_tasks, method, print_fn=lambda text: print(text, flush=True),
                       namespace=namespace, use_sim_time=use_sim_time)

    def on_signal(signum, frame) -> None:
        if node.stop_requested:   # a second Ctrl-C: stop waiting for the nodes
            raise KeyboardInterrupt
        node.stop_requested = True
        _say_from_signal_handler("\ncugro pipeline: stopping (finished datasets and checkpoints are kept) ...")

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    code = 0
    try:
        node.run()
        print(f"[{node.clock()}] all {num_tasks} tasks learned and evaluated over topics", flush=True)
    except Interrupted:
        code = 130
    except PipelineError as exc:
        print(f"cugro pipeline: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        try:
            written = node.write_results()
            node.stop_nodes()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            node.destroy_node()
            rclpy.try_shutdown()
    return code, written, node.clock()
