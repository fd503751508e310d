"""Ctrl-C under `ros2 launch`: seconds from SIGINT to process exit of every node, mid-work.

    python benchmarks/bench_node_stop.py                       # 3 pipelines, each stopped node by node
    python benchmarks/bench_node_stop.py --stop together       # all nodes at once (the user's Ctrl-C)
    python benchmarks/bench_node_stop.py --stop together --pipelines 2   # two namespaced launches at once
    python benchmarks/bench_node_stop.py --reps 5 --stop both

What launch/continual.launch.py starts (the file itself, run with the stand-ins of test/node_process.py),
each installed executable (install/cugro_ros/lib/cugro_ros/<exe>) in a process group of its own, with
config/pipeline_test.yaml but for two changes that keep every node busy when the stop comes:

- the learner learns with `behavior.epochs` / `state.epochs` / `critic.steps` big enough that task 0
  takes minutes: it is stopped mid-learning (in its worker process, runs/learn_job.py);
- the evaluation policy serves a tiny checkpoint trained here first, so /eval/simulator and
  /eval/policy run their closed loop; the collector, /simulator and the recorder collect and record.

Once the learner reports a training phase with steps done (its ~/progress) and the policy reports
"serving", the nodes are stopped as launch stops them on Ctrl-C: the terminal's SIGINT to the process
group (the node and, for the learner, its worker), `--gap` s later launch's own SIGINT to the node.
`--stop one`: one node at a time, each waited for (its stop alone); `together`: every node of every
pipeline at once (a loaded machine: 6 or 12 processes tearing down on the same cores). Launch
escalates to SIGTERM 5 s after its SIGINT; the goal is about 1 s.

Printed per node: median and max seconds from the first SIGINT to exit, exit codes, and whether the
learner's worker was gone by then. A node still running after `--timeout` s is killed and counted.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))

from cugro_ros.ros.env import isolate_ros_env  # noqa: E402

isolate_ros_env()   # before rclpy: loopback, a claimed domain unless ROS_DOMAIN_ID is exported

import yaml  # noqa: E402
from node_process import INSTALL_LIB, launch_file_nodes, ros_args_of_launch_node  # noqa: E402

# Task 0 takes minutes at these sizes: the stop always lands in a training phase.
LEARNER_OVERRIDES = ["behavior.epochs=400", "state.epochs=100", "critic.steps=100000", "log_every=5"]
TINY = {"behavior.steps": 5, "state.steps": 5, "critic.steps": 5}


def tiny_run_dir(out: Path) -> Path:
    """A 2-task run directory for the evaluation policy (a few seconds at the `test` profile)."""
    code = ("import sys, torch; torch.set_num_threads(1)\n"
            "from pathlib import Path\n"
            "from cugro_ros.core.cugro.config import load_config\n"
            "from cugro_ros.core.cugro.rollouts import scripted_dataset\n"
            "from cugro_ros.core.tasks import reference_tasks\n"
            "from cugro_ros.runs.trainer import ContinualTrainer\n"
            "specs = reference_tasks('halfcheetah_vel', 2, horizon=40)\n"
            f"ContinualTrainer(load_config('test', {TINY!r}), 'cugro', Path(sys.argv[1]), final=False).run(\n"
            "    [scripted_dataset(s, 60, seed=s.index) for s in specs])\n")
    subprocess.run([sys.executable, "-c", code, str(out)], check=True, cwd=ROOT, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, env=dict(os.environ, PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1"))
    return out


def params_file(work: Path, policy_run: Path) -> Path:
    data = yaml.safe_load((ROOT / "config" / "pipeline_test.yaml").read_text())
    data["learner"]["ros__parameters"]["config_overrides"] = LEARNER_OVERRIDES
    data["learner"]["ros__parameters"]["progress_period_s"] = 0.1
    data["eval"]["policy"]["ros__parameters"]["checkpoint"] = str(policy_run)
    data["eval"]["policy"]["ros__parameters"]["checkpoint_roots"] = [str(policy_run.parent)]
    path = work / "pipeline_bench.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


class Proc:
    """One node as launch starts it (own process group here, as the terminal gives a command)."""

    def __init__(self, key: str, executable: str, args: list[str], cwd: Path):
        self.key, self.log = key, cwd / f"{key}.log"
        cmd = [str(INSTALL_LIB / executable), "--ros-args", *args]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        env.setdefault("OMP_NUM_THREADS", "1")
        self._out = open(self.log, "w")
        self.proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=self._out, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self.sigint_at: float | None = None
        self.exit_at: float | None = None
        self.worker_pid: int | None = None
        self.worker_gone_at_exit: bool | None = None
        self.killed = False

    def alive(self) -> bool:
        return self.proc.poll() is None

    def interrupt_group(self) -> None:
        self.sigint_at = time.monotonic()
        threading.Thread(target=self._wait, daemon=True).start()
        try:
            os.killpg(self.proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass

    def interrupt_node(self) -> None:
        if self.alive():
            try:
                self.proc.send_signal(signal.SIGINT)
            except ProcessLookupError:
                pass

    def _wait(self) -> None:
        self.proc.wait()
        self.exit_at = time.monotonic()
        if self.worker_pid is not None:
            self.worker_gone_at_exit = not _alive(self.worker_pid)

    @property
    def seconds(self) -> float | None:
        if self.killed or self.exit_at is None or self.sigint_at is None:
            return None
        return self.exit_at - self.sigint_at

    def output(self) -> str:
        if not self._out.closed:
            self._out.flush()
        return self.log.read_text(errors="replace")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): it has exited
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class Watcher:
    """Learner progress and policy diagnostics of every pipeline (rclpy in this process)."""

    def __init__(self, namespaces: list[str]):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import String

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("stop_bench", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.progress: dict[str, dict] = {}
        self.diag: dict[str, dict[str, tuple[str, dict]]] = {}
        for ns in namespaces:
            self.node.create_subscription(String, f"{ns}/learner/progress",
                                          lambda m, ns=ns: self.progress.__setitem__(ns, json.loads(m.data)), 10)
            self.node.create_subscription(DiagnosticArray, f"{ns}/diagnostics",
                                          lambda m, ns=ns: self._on_diag(ns, m), 50)

    def _on_diag(self, ns: str, msg) -> None:
        for s in msg.status:
            self.diag.setdefault(ns, {})[s.name] = (s.message, {kv.key: kv.value for kv in s.values})

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def busy(watcher: Watcher, ns: str) -> bool:
    prog = watcher.progress.get(ns, {})
    learning = prog.get("state") == "learning" and prog.get("phase") in ("state", "behavior", "critic") \
        and prog.get("step", 0) > 0
    policy = watcher.diag.get(ns, {}).get(f"{ns}/eval/policy", ("", {}))[0]
    return learning and policy.startswith("serving")


def one_pipeline_run(args, work: Path, params: Path, watcher: Watcher, namespaces: list[str], stop: str) -> list[Proc]:
    procs: list[Proc] = []
    for ns in namespaces:
        launch_args = {"params_file": str(params)}
        if ns:
            launch_args["namespace"] = ns.lstrip("/")
        for n in launch_file_nodes(ROOT / "launch" / "continual.launch.py", **launch_args):
            key = f"{n.get('namespace') or ''}/{n['name']}".replace("/", "_").strip("_")
            procs.append(Proc(key, n["executable"], ros_args_of_launch_node(n), work))
    try:
        deadline = time.monotonic() + args.start_timeout
        while not all(busy(watcher, ns) for ns in namespaces):
            for p in procs:
                if not p.alive():
                    raise RuntimeError(f"{p.key} exited ({p.proc.returncode}) before the stop:\n{p.output()[-2000:]}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"not busy after {args.start_timeout} s: progress {watcher.progress}")
            watcher.spin(0.1)
        watcher.spin(args.busy_s)          # well inside the phase
        for ns in namespaces:
            worker = watcher.diag[ns].get(f"{ns}/learner", ("", {}))[1].get("worker_pid")
            for p in procs:
                if p.key == f"{ns.strip('/')}_learner".strip("_") and worker:
                    p.worker_pid = int(worker)
        if stop == "one":
            # learner first (mid-learning), then the rest, as the nodes keep each other busy
            order = sorted(procs, key=lambda p: ("learner" not in p.key, "policy" not in p.key, p.key))
            for p in order:
                p.interrupt_group()
                time.sleep(args.gap)
                p.interrupt_node()
                _wait_or_kill(p, args.timeout)
                watcher.spin(0.2)
        else:
            for p in procs:
                p.interrupt_group()
            time.sleep(args.gap)
            for p in procs:
                p.interrupt_node()
            for p in procs:
                _wait_or_kill(p, args.timeout)
        time.sleep(0.05)
    finally:
        for p in procs:
            if p.alive():
                p.proc.kill()
                p.proc.wait()
            p._out.close()
    return procs


def _wait_or_kill(p: Proc, timeout: float) -> bool:
    try:
        p.proc.wait(timeout)
        while p.exit_at is None:
            time.sleep(0.001)
        return True
    except subprocess.TimeoutExpired:
        p.killed = True
        p.proc.kill()
        p.proc.wait()
        return False


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reps", type=int, default=3, help="pipelines started and stopped, per stop mode")
    parser.add_argument("--stop", choices=("one", "together", "both"), default="one")
    parser.add_argument("--pipelines", type=int, default=1, help="namespaced pipelines run side by side")
    parser.add_argument("--gap", type=float, default=0.05, help="s between the group's SIGINT and launch's")
    parser.add_argument("--busy-s", type=float, default=1.0, help="s of work after the nodes are busy")
    parser.add_argument("--timeout", type=float, default=20.0, help="s before a stopping node is killed")
    parser.add_argument("--start-timeout", type=float, default=240.0)
    parser.add_argument("--keep", action="store_true", help="keep the work directory (node logs)")
    args = parser.parse_args()
    for exe in ("learner", "policy", "simulator", "collector", "recorder"):
        if not (INSTALL_LIB / exe).exists():
            sys.exit(f"{INSTALL_LIB / exe} missing: run scripts/setup.sh")
    namespaces = [""] if args.pipelines == 1 else [f"/robot{k}" for k in range(args.pipelines)]
    base = Path(tempfile.mkdtemp(prefix="cugro_stop_bench_"))
    print(f"ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}, work directory {base}", flush=True)
    policy_run = tiny_run_dir(base / "policy_run" / "ckpt")
    modes = ["one", "together"] if args.stop == "both" else [args.stop]
    results: dict[tuple[str, str], list[float | None]] = {}
    codes: dict[tuple[str, str], list[int]] = {}
    workers: dict[tuple[str, str], list[bool | None]] = {}
    watcher = Watcher(namespaces)
    try:
        for mode in modes:
            for rep in range(args.reps):
                work = base / f"{mode}_{rep}"
                work.mkdir()
                params = params_file(work, policy_run)
                procs = one_pipeline_run(args, work, params, watcher, namespaces, mode)
                watcher.progress.clear()
                watcher.diag.clear()
                line = []
                for p in procs:
                    results.setdefault((mode, p.key), []).append(p.seconds)
                    codes.setdefault((mode, p.key), []).append(p.proc.returncode)
                    if p.worker_pid is not None:
                        workers.setdefault((mode, p.key), []).append(p.worker_gone_at_exit)
                    shown = "KILLED" if p.seconds is None else f"{p.seconds:.2f}s"
                    line.append(f"{p.key} {shown} (exit {p.proc.returncode})")
                    if "Traceback" in p.output():
                        line[-1] += " TRACEBACK"
                print(f"[{mode} {rep + 1}/{args.reps}] " + ", ".join(line), flush=True)
    finally:
        watcher.close()
    print(f"\nSIGINT (group, then the node {args.gap:g} s later) to exit, {args.reps} rep(s), "
          f"{args.pipelines} pipeline(s):")
    print(f"{'stop':9} {'node':24} {'median s':>9} {'max s':>7}  exit codes   worker gone at exit")
    for (mode, key), values in results.items():
        done = [v for v in values if v is not None]
        med = f"{statistics.median(done):9.2f}" if done else f"{'-':>9}"
        mx = f"{max(done):7.2f}" if len(done) == len(values) else f"{'KILLED':>7}"
        gone = workers.get((mode, key))
        print(f"{mode:9} {key:24} {med} {mx}  {str(codes[(mode, key)]):12} {'' if gone is None else gone}")
    if not args.keep:
        import shutil

        shutil.rmtree(base, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
