"""`cugro replay FILE...`: the arguments; the replayer itself is cugro_ros/ros/nodes/replayer.py."""

from __future__ import annotations

import argparse
import math

from cugro_ros.commands.arguments import at_least

NAME = "replay"
HELP = "publish recorded dataset files back onto their topics (recorded QoS, order and rate, or --fast)"


def _bounded(low: float, high: float, *, low_open: bool = False):
    """An argparse type: a finite float in [low, high] ((low, high] with low_open); nan, inf are refused."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
        if not (math.isfinite(value) and (value > low if low_open else value >= low) and value <= high):
            raise argparse.ArgumentTypeError(f"{text} is not in {'(' if low_open else '['}{low:g}, {high:g}]")
        return value
    return parse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="dataset files, replayed in this order")
    parser.add_argument("--fast", action="store_true", help="no timing: publish as fast as the subscribers "
                        "acknowledge (reliable topics wait for acks every --ack-batch messages)")
    parser.add_argument("--rate", type=_bounded(1e-3, 1e6), default=1.0,
                        help="speed factor on the recorded timing (default 1)")
    parser.add_argument("--remap", action="append", default=[], metavar="FROM:=TO", help="publish topic FROM on TO")
    parser.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                        help="publish only these recorded topics (e.g. /transition; default: all)")
    parser.add_argument("--start-offset", type=_bounded(0.0, 1e9), default=0.0, metavar="S",
                        help="start S seconds into the recording (the files laid end to end); the last task "
                        "message before that point is published first")
    parser.add_argument("--loop", action="store_true", help="replay the files again and again until SIGINT")
    parser.add_argument("--clock", type=_bounded(0.0, 1e4, low_open=True), nargs="?", const=40.0, default=None,
                        metavar="HZ", help="publish the recorded time on /clock (rosgraph_msgs/Clock), HZ times per "
                        "second (default 40), for nodes with use_sim_time")
    parser.add_argument("--wait-subscribers", type=at_least(0), default=1, metavar="N",
                        help="wait for N subscribers on the transition and the task topic before starting "
                        "(default 1; 0: none)")
    parser.add_argument("--wait-timeout", type=_bounded(0.0, 86400.0), default=10.0,
                        help="seconds to wait for them (then go on)")
    parser.add_argument("--settle", type=_bounded(0.0, 3600.0), default=0.5,
                        help="seconds to wait after the subscribers matched")
    parser.add_argument("--ack-batch", type=at_least(1), default=500, help="--fast: messages between waits for acks")
    parser.add_argument("--ack-timeout", type=_bounded(0.0, 86400.0, low_open=True), default=10.0,
                        help="seconds to wait for acks each time")
    parser.add_argument("--depth", type=at_least(1), default=1000, help="KEEP_LAST depth when the recording has none")
    parser.add_argument("--linger", type=_bounded(0.0, 86400.0), default=1.0,
                        help="seconds to stay up after the last message so "
                        "late subscribers get the latched task")


def run(args: argparse.Namespace) -> int:
    from cugro_ros.ros.nodes.replayer import replay

    return replay(args)
