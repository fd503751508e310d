"""Recorder under load: the highest transition rate it records for `--duration` s with zero loss.

    python benchmarks/bench_recorder.py                       # 10k, 15k, 20k, 25k transitions/s, 30 s each
    python benchmarks/bench_recorder.py --rates 10000 --duration 30

Three processes, as in a real run: this one (orchestration only), the recorder node
(`python -m cugro_ros.ros.nodes.recorder`, its default parameters but the output directory) and a
load generator (this script with `--generate`) that publishes HalfCheetah-sized transitions
(572 bytes of CDR) with the simulator's QoS, each with its sequence number, at a fixed rate
paced every millisecond. After the stream the recorder gets SIGINT, finishes the file, and the
file is read back: every sequence number 0..N-1 must be there exactly once.

A publisher in a second thread of the recording process would starve its executor (see
shared/design/ros-environment.md), hence the separate generator process.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cugro_ros.ros.env import isolate_ros_env  # noqa: E402

# Before anything imports rclpy. The orchestrator claims a fresh domain; the generator (this
# script again) and the recorder inherit it.
isolate_ros_env(keep_domain="--generate" in sys.argv or "--sink" in sys.argv)


def generate(rate: float, duration: float, index: int, depth: int) -> int:
    """The load generator process: publish `rate * duration` transitions, print a JSON summary."""
    import numpy as np
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray, String

    from cugro_ros.core.tasks import reference_tasks
    from cugro_ros.core.transition import TransitionLayout
    from cugro_ros.ros import common

    rclpy.init()
    node = rclpy.create_node("load_generator")
    task_pub = node.create_publisher(String, common.TASK_TOPIC, common.LATCHED_QOS)
    qos = common.STREAM_QOS if depth <= 0 else QoSProfile(
        depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    pub = node.create_publisher(Float64MultiArray, common.TRANSITION_TOPIC, qos)
    layout = TransitionLayout(17, 6)
    rng = np.random.default_rng(0)
    vector = layout.pack(seq=0, episode=0, step=0, obs=rng.standard_normal(17), action=rng.uniform(-1, 1, 6),
                         reward=rng.standard_normal(), next_obs=rng.standard_normal(17), terminated=False,
                         truncated=False)
    template = bytearray(serialize_message(common.transition_msg(layout, vector)))
    seq_at = len(template) - 8 * layout.width + 8 * layout.offsets["seq"]
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            print(json.dumps({"error": "no recorder subscription after 30 s"}), flush=True)
            return 1
        time.sleep(0.05)
    time.sleep(1.0)  # let discovery settle on the recorder's side too
    spec = reference_tasks("halfcheetah_vel", 5)[index % 5]
    task_pub.publish(common.task_msg(spec))
    time.sleep(0.5)
    n = int(rate * duration)
    sent = 0
    t0 = time.perf_counter()
    while sent < n:
        due = min(n, int((time.perf_counter() - t0) * rate) + 1)
        while sent < due:
            struct.pack_into("<d", template, seq_at, float(sent))
            pub.publish(bytes(template))
            sent += 1
        time.sleep(0.0005)
    elapsed = time.perf_counter() - t0
    acked = pub.wait_for_all_acked(Duration(seconds=30))
    print(json.dumps({"sent": sent, "seconds": elapsed, "rate": sent / elapsed, "acked": acked,
                      "spec": spec.to_dict()}), flush=True)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def sink(queue_depth: int, timeout: float) -> int:
    """Baseline process: a bare raw subscriber (EventsExecutor, the recorder's QoS) that only keeps
    the bytes; it stops 3 s after the stream ends and prints how many distinct seq numbers came."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray

    from cugro_ros.core.transition import TransitionLayout
    from cugro_ros.ros import common

    rclpy.init()
    node = rclpy.create_node("baseline_sink")
    got: list[bytes] = []
    qos = QoSProfile(depth=queue_depth, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    node.create_subscription(Float64MultiArray, common.TRANSITION_TOPIC, got.append, qos, raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    deadline, last_n, last_change = time.monotonic() + timeout, 0, time.monotonic()
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
        if len(got) != last_n:
            last_n, last_change = len(got), time.monotonic()
        elif last_n and time.monotonic() - last_change > 3.0:
            break
    layout = TransitionLayout(17, 6)
    at = -8 * layout.width + 8 * layout.offsets["seq"]
    seq = {int(struct.unpack_from("<d", b, len(b) + at)[0]) for b in got}
    print(json.dumps({"received": len(got), "unique": len(seq)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def run_baseline(rate: float, duration: float, index: int, queue_depth: int, pub_depth: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, __file__, "--sink", "--queue-depth", str(queue_depth), "--duration",
                             str(duration)], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    command = [sys.executable, __file__, "--generate", "--rates", str(rate), "--duration", str(duration),
               "--index", str(index), "--publisher-depth", str(pub_depth)]
    gen = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=duration * 4 + 120)
    out, _ = proc.communicate(timeout=duration * 4 + 120)
    sent = json.loads([x for x in gen.stdout.splitlines() if x.startswith("{")][-1])
    got = json.loads([x for x in out.splitlines() if x.startswith("{")][-1])
    return {"sent": sent["sent"], "published_rate": sent["rate"], "missing": sent["sent"] - got["unique"]}


def run_rate(rate: float, duration: float, index: int, out_dir: Path, queue_depth: int, pub_depth: int) -> dict:
    from cugro_ros.core.data.mcap_io import read_dataset

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    recorder = subprocess.Popen(
        [sys.executable, "-m", "cugro_ros.ros.nodes.recorder", "--ros-args", "-p", f"output_dir:={out_dir}",
         "-p", "file_pattern:=rate{index}.mcap", "-p", f"queue_depth:={queue_depth}"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        command = [sys.executable, __file__, "--generate", "--rates", str(rate), "--duration", str(duration),
                   "--index", str(index), "--publisher-depth", str(pub_depth)]
        gen = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=duration * 4 + 120)
        lines = [line for line in gen.stdout.splitlines() if line.startswith("{")]
        summary = json.loads(lines[-1]) if lines else {"error": gen.stdout + gen.stderr}
        t_stop = time.perf_counter()
        recorder.send_signal(signal.SIGINT)  # the recorder writes its backlog, then finishes the file
        log, _ = recorder.communicate(timeout=300)
        drain_s = time.perf_counter() - t_stop
    finally:
        if recorder.poll() is None:
            recorder.kill()
    if "error" in summary:
        return {"rate": rate, "error": summary["error"][-2000:]}
    path = out_dir / f"rate{index % 5}.mcap"
    import numpy as np

    ds = read_dataset(path)  # the full validation: a finished, readable dataset file
    seq = _seq_numbers(path)
    unique = np.unique(seq)
    missing = summary["sent"] - len(unique)
    return {"rate": rate, "published_rate": summary["rate"], "sent": summary["sent"], "recorded": len(ds),
            "missing": int(missing), "duplicates": int(len(seq) - len(unique)), "shutdown_drain_s": drain_s,
            "file_bytes": path.stat().st_size, "recorder_log_tail": log.strip().splitlines()[-1:]}


def _seq_numbers(path: Path):
    """The seq field of every recorded transition (read with our reader's block API)."""
    import numpy as np

    from cugro_ros.core.data.cdr import decode_transitions, parse_transition_header
    from cugro_ros.core.data.mcap_reader import McapFile

    out = []
    with McapFile(path) as f:
        tr = next(c.id for c in f.channels.values() if c.topic.endswith("transition"))
        cdr = None
        for _, rows in f.iter_channel_blocks(tr):
            cdr = cdr or parse_transition_header(rows[0].tobytes())
            out.append(decode_transitions(cdr, rows)[:, cdr.layout.offsets["seq"]])
    return np.concatenate(out).astype(np.int64)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rates", default="10000,15000,20000,25000", help="transitions/s to try, in order")
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of stream per rate")
    parser.add_argument("--queue-depth", type=int, default=10000, help="the recorder's queue_depth parameter")
    parser.add_argument("--publisher-depth", type=int, default=0, help="KEEP_LAST depth of the generator's "
                        "publisher (0: the simulator's STREAM_QOS, depth 1000)")
    parser.add_argument("--all", action="store_true", help="go on after the first rate with loss")
    parser.add_argument("--baseline", action="store_true", help="also run each rate into a bare raw subscriber "
                        "(the transport's own limit on this machine, same QoS)")
    parser.add_argument("--generate", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--sink", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--index", type=int, default=0, help=argparse.SUPPRESS)
    args = parser.parse_args()
    rates = [float(r) for r in args.rates.split(",")]
    if args.generate:
        return generate(rates[0], args.duration, args.index, args.publisher_depth)
    if args.sink:
        return sink(args.queue_depth, args.duration * 4 + 60)
    out_dir = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    pub_depth = args.publisher_depth or "1000 (STREAM_QOS)"
    print(f"recorder benchmark: {args.duration:g} s per rate, recorder queue_depth {args.queue_depth}, publisher "
          f"depth {pub_depth}, files in {out_dir}, ROS_DOMAIN_ID {os.environ['ROS_DOMAIN_ID']}", flush=True)
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", flush=True)
    results, best = [], None
    for i, rate in enumerate(rates):
        r = run_rate(rate, args.duration, i, out_dir, args.queue_depth, args.publisher_depth)
        results.append(r)
        if "error" in r:
            print(f"  {rate:8,.0f}/s: error: {r['error']}", flush=True)
            break
        ok = r["missing"] == 0 and r["duplicates"] == 0 and r["recorded"] == r["sent"]
        print(f"  target {rate:8,.0f}/s: published {r['sent']:,} at {r['published_rate']:,.0f}/s, recorded "
              f"{r['recorded']:,}, missing {r['missing']:,}, duplicates {r['duplicates']}, shutdown drain "
              f"{r['shutdown_drain_s']:.1f} s, {r['file_bytes'] / max(r['recorded'], 1):.0f} bytes/transition"
              f" -> {'ZERO LOSS' if ok else 'LOSS'}", flush=True)
        if args.baseline:
            b = run_baseline(rate, args.duration, i, args.queue_depth, args.publisher_depth)
            print(f"  baseline {rate:8,.0f}/s: bare raw subscriber, published {b['sent']:,} at "
                  f"{b['published_rate']:,.0f}/s, missing {b['missing']:,}", flush=True)
        if ok:
            best = r
        elif not args.all:
            break
    print()
    if best:
        print(f"highest rate recorded with zero loss for {args.duration:g} s: {best['published_rate']:,.0f} "
              f"transitions/s (target {best['rate']:,.0f}/s, {best['sent']:,} transitions)")
    else:
        print("no rate was recorded with zero loss")
    return 0


if __name__ == "__main__":
    sys.exit(main())
