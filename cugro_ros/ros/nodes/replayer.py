"""The replayer behind `cugro replay FILE...`: publishes recorded datasets back onto their topics,
as `ros2 bag play` would.

For each file, in the order given: the task message first (on a latched publisher, as it was
offered), then every transition in recorded order, at the recorded rate (`--rate` scales it) or,
with `--fast`, as fast as the subscribers acknowledge them. The recorded CDR bytes are published
unchanged (`Publisher.publish(bytes)`), with the QoS recorded in each channel's
`offered_qos_profiles` (history/depth: as recorded; when the graph did not report them,
KEEP_LAST `--depth`). Topics can be renamed with `--remap FROM:=TO`.

As `ros2 bag play` does: `--topics T...` publishes only those recorded topics; `--start-offset S`
starts S seconds into the recording (the files' recorded times laid end to end), publishing the
last task message before that point first, since every transition needs its task; `--loop`
replays the files again until SIGINT; `--clock [HZ]` publishes the recorded time on `/clock`
(rosgraph_msgs/Clock) HZ times per second of wall time (default 40), for nodes with use_sim_time.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter

import numpy as np


def _qos(profiles: list[dict], default_depth: int):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    p = profiles[0] if profiles else {}
    durability = DurabilityPolicy.TRANSIENT_LOCAL if p.get("durability") == "transient_local" \
        else DurabilityPolicy.VOLATILE
    reliability = ReliabilityPolicy.BEST_EFFORT if p.get("reliability") == "best_effort" \
        else ReliabilityPolicy.RELIABLE
    if p.get("history") == "keep_all":
        return QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=reliability, durability=durability)
    depth = int(p.get("depth") or 0)
    if depth <= 0:
        depth = 1 if durability == DurabilityPolicy.TRANSIENT_LOCAL else default_depth
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability, durability=durability)


def _msg_class(type_name: str):
    import importlib

    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class _Replayer:
    def __init__(self, node, args: argparse.Namespace):
        self.node, self.args = node, args
        self.remap = {}
        for item in args.remap:
            if ":=" not in item:
                raise ValueError(f"--remap expects FROM:=TO, got '{item}'")
            src, dst = item.split(":=", 1)
            self.remap[src] = dst
        self.publishers: dict[str, object] = {}
        self.reliable: dict[str, bool] = {}
        self.published = 0
        self.skipped = 0
        self.skipped_reasons: Counter[str] = Counter()
        self.topics = set(args.topics) if args.topics else None
        self.rewind()
        self.clock = None
        if args.clock is not None:
            from rclpy.qos import QoSProfile
            from rosgraph_msgs.msg import Clock

            self.clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=1))
            self.clock_period = 1.0 / args.clock
            self.clock_last = -float("inf")
            self._clock_msg = Clock

    def publish_clock(self, log_time_ns: int, force: bool = False) -> None:
        """/clock = the recorded time, at most --clock times per second of wall time (or `force`)."""
        if self.clock is None:
            return
        now = time.monotonic()
        if force or now - self.clock_last >= self.clock_period:
            msg = self._clock_msg()
            msg.clock.sec, msg.clock.nanosec = divmod(int(log_time_ns), 1_000_000_000)
            self.clock.publish(msg)
            self.clock_last = now

    def rewind(self) -> None:
        """Back to the start of the recording for a (new) round: the whole --start-offset to skip again."""
        self.offset_ns = int(round(self.args.start_offset * 1e9))     # what is left of it, in ns

    def wanted(self, topic: str) -> bool:
        return self.topics is None or topic in self.topics

    def publisher(self, topic: str, type_name: str, qos_profiles: list[dict]):
        topic = self.remap.get(topic, topic)
        if topic not in self.publishers:
            qos = _qos(qos_profiles, self.args.depth)
            self.publishers[topic] = self.node.create_publisher(_msg_class(type_name), topic, qos)
            from rclpy.qos import ReliabilityPolicy

            self.reliable[topic] = qos.reliability == ReliabilityPolicy.RELIABLE
        return self.publishers[topic]

    def wait_for_subscribers(self, pubs: dict[str, object]) -> None:
        """Until every publisher in `pubs` (topic -> publisher) has --wait-subscribers matched subscribers.

        Both topics count: a task message sent before its subscriber matched is lost for a fast replay of
        several files (the latched depth-1 task topic then delivers only the newest task on match).
        """
        want = self.args.wait_subscribers
        if want <= 0:
            return
        deadline = time.monotonic() + self.args.wait_timeout
        for topic, pub in pubs.items():
            while pub.get_subscription_count() < want:
                if time.monotonic() > deadline:
                    print(f"cugro replay: only {pub.get_subscription_count()} of {want} subscriber(s) on {topic} "
                          f"after {self.args.wait_timeout:g} s; replaying anyway", file=sys.stderr)
                    return
                time.sleep(0.02)
        # Our side sees the match before the subscriber's side does; what is sent in between is
        # only repaired after the next heartbeat (seconds). A short settle avoids that stall.
        time.sleep(self.args.settle)

    def wait_acked(self) -> None:
        from rclpy.duration import Duration

        for topic, pub in self.publishers.items():
            if self.reliable[topic] and not pub.wait_for_all_acked(Duration(seconds=self.args.ack_timeout)):
                print(f"cugro replay: subscribers of {topic} did not acknowledge within {self.args.ack_timeout:g} s",
                      file=sys.stderr)

    def bad_rows(self, path: str, rows) -> np.ndarray:
        """Rows with values no reader may take (NaN, float32 overflow, bad counters/flags): never published,
        counted and named (a file written before the recorder checked values, or edited by hand)."""
        from cugro_ros.core.data import cdr as cdr_mod

        if len(rows) == 0:
            return np.zeros(0, dtype=bool)
        layout_cdr = cdr_mod.parse_transition_header(rows[0].tobytes(), f"{path}: transition")
        problems = layout_cdr.layout.value_problems(cdr_mod.decode_transitions(layout_cdr, rows))
        bad = np.zeros(len(rows), dtype=bool)
        for name, reason, mask in problems:
            bad |= mask
            self.skipped_reasons[f"{name}: {reason}"] += int(mask.sum())
        if bad.any():
            self.skipped += int(bad.sum())
            print(f"cugro replay: {path}: {int(bad.sum())} transition(s) with bad values not published "
                  f"({', '.join(f'{n} {r}' for n, r, _ in problems)})", file=sys.stderr)
        return bad

    def replay_file(self, path: str, first: bool, progress) -> int:
        from cugro_ros.core.data import msg_defs
        from cugro_ros.core.data.dataset_format import parse_qos_yaml
        from cugro_ros.core.data.dataset_reader import find_channel
        from cugro_ros.core.data.mcap_reader import McapFile

        with McapFile(path) as f:
            task_meta = f.metadata_dict().get("cugro_task", {})
            tr = find_channel(f, msg_defs.FLOAT64_MULTI_ARRAY, task_meta.get("transition_topic"), "/transition")
            task = find_channel(f, msg_defs.STRING, task_meta.get("task_topic"), "/task")
            unknown = sorted((self.topics or set()) - {task.topic, tr.topic})
            if unknown:   # a typo would replay nothing and report success
                raise ValueError(f"{path}: --topics {' '.join(unknown)}: not recorded in this file "
                                 f"(it has {task.topic} and {tr.topic})")
            task_pub = self.publisher(task.topic, msg_defs.STRING,
                                      parse_qos_yaml(task.metadata.get("offered_qos_profiles", "")))
            tr_pub = self.publisher(tr.topic, msg_defs.FLOAT64_MULTI_ARRAY,
                                    parse_qos_yaml(tr.metadata.get("offered_qos_profiles", "")))
            if first:
                self.wait_for_subscribers({self.remap.get(tr.topic, tr.topic): tr_pub,
                                           self.remap.get(task.topic, task.topic): task_pub})
            tasks = f.read_messages(task.id)
            t_first = min([t for t, _ in tasks[:1]] + [f.statistics.message_start_time]) if f.statistics else None
            t_last = f.statistics.message_end_time if f.statistics else t_first
            # --start-offset: skip the recording's first S seconds (across files, laid end to end)
            start = None
            if self.offset_ns > 0 and t_first is not None:
                start = t_first + self.offset_ns
                self.offset_ns = max(0, self.offset_ns - (t_last - t_first))
            t0 = start if start is not None else t_first
            # The schedule is absolute: a message made late by a stall goes out at once, as in `ros2 bag
            # play`. A late *first* transition (reading and checking the first block comes after the clock
            # starts) would make every one after it late too (40 messages paced for 0.49 s went out in
            # 0.25 s, once in CI), so the first transition's own lateness moves the clock.
            clock0 = time.monotonic()
            rate = self.args.rate
            send_task, send_transitions = self.wanted(task.topic), self.wanted(tr.topic)
            k = 0  # next task message
            sent = 0
            paced = False  # a transition of this file paced yet

            def pace(log_time: int, first: bool = False) -> None:
                nonlocal clock0
                if self.args.fast or t0 is None:
                    self.publish_clock(log_time)
                    return
                if first:   # a late first transition moves the schedule: the rest keep their spacing
                    clock0 = max(clock0, time.monotonic() - (log_time - t0) / 1e9 / rate)
                while True:
                    now = time.monotonic()
                    delay = clock0 + (log_time - t0) / 1e9 / rate - now
                    if self.clock is not None:   # the recorded time that corresponds to now, not past the next message
                        self.publish_clock(min(log_time, t0 + int((now - clock0) * rate * 1e9)))
                    if delay <= 0:
                        return
                    time.sleep(min(delay, self.clock_period) if self.clock is not None else delay)

            def publish_task(upto: int | None) -> None:
                nonlocal k, sent
                while k < len(tasks) and (upto is None or tasks[k][0] <= upto):
                    if start is None or tasks[k][0] >= start:
                        pace(tasks[k][0])
                    if send_task:
                        task_pub.publish(tasks[k][1])
                        sent += 1
                        self.published += 1
                    k += 1

            # the task message first; after an offset, the newest one recorded before it
            publish_task(None if not tasks else max(tasks[0][0], start or 0))
            for times, rows in f.iter_channel_blocks(tr.id):
                times = times.tolist()
                bad = self.bad_rows(path, rows) if send_transitions else np.zeros(len(rows), dtype=bool)
                for i in range(len(rows)):
                    if k < len(tasks) and tasks[k][0] <= times[i]:
                        publish_task(times[i])
                    if bad[i] or not send_transitions or (start is not None and times[i] < start):
                        continue
                    pace(times[i], first=not paced)
                    paced = True
                    tr_pub.publish(rows[i].tobytes())
                    sent += 1
                    self.published += 1   # as it goes: an interrupted replay reports what went out
                    if self.args.fast and sent % self.args.ack_batch == 0:
                        self.wait_acked()
                progress(len(rows))
            publish_task(None)
            if t_last is not None:
                self.publish_clock(t_last, force=True)
            if self.args.fast:
                # the next file's task message replaces this one in the latched depth-1 history: unacked
                # (a subscriber whose side matched late, seen on a loaded CI machine), it would be lost
                self.wait_acked()
        return sent


def replay(args: argparse.Namespace) -> int:
    """`cugro replay` with its parsed arguments (commands/replay.py); the exit code."""
    from cugro_ros.ros.env import isolate_ros_env

    isolate_ros_env()  # before rclpy: loopback discovery, the user's ROS_DOMAIN_ID if set
    if args.rate <= 0:
        print("cugro replay: --rate must be > 0", file=sys.stderr)
        return 2
    import rclpy

    from cugro_ros.core.data.dataset import DatasetError
    from cugro_ros.core.data.mcap_io import dataset_info
    from cugro_ros.core.progress import ProgressLog

    try:
        total = sum(dataset_info(p).get("transitions", 0) for p in args.files)
    except DatasetError as exc:
        print(f"cugro replay: {exc}", file=sys.stderr)
        return 1
    rclpy.init()
    node = rclpy.create_node("replay")
    started = time.monotonic()
    try:
        replayer = _Replayer(node, args)
        rounds = 0
        with ProgressLog(every_s=10.0).bar(total, "replay", unit="tr") as bar:
            while True:       # --loop: until SIGINT (KeyboardInterrupt below)
                for i, path in enumerate(args.files):
                    replayer.replay_file(path, i == 0 and rounds == 0, bar.update)
                rounds += 1
                if not args.loop:
                    break
                replayer.rewind()
                print(f"cugro replay: round {rounds} done, looping", file=sys.stderr, flush=True)
        replayer.wait_acked()
        elapsed = time.monotonic() - started
        print(f"published {replayer.published} messages from {len(args.files)} file(s) in {elapsed:.2f} s "
              f"({replayer.published / max(elapsed, 1e-9):.0f} messages/s)"
              + (f"; {replayer.skipped} transition(s) with bad values not published "
                 f"({dict(replayer.skipped_reasons)})" if replayer.skipped else ""))
        time.sleep(max(0.0, args.linger))
    except (DatasetError, ValueError) as exc:
        print(f"cugro replay: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:      # the way out of --loop (or any replay): a clean stop
        print(f"cugro replay: interrupted after {replayer.published} messages", file=sys.stderr)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
