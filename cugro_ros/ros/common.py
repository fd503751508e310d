"""What every node shares: topic names, QoS profiles, message <-> array conversion, diagnostics and the
`main()` of a node (`run_node`); its parameters are declared from its spec by ros/parameters.py.

Topic names are relative so that `--ros-args -r __ns:=/robot1` and remapping work. The
interfaces are documented in docs/interfaces.md.
"""

from __future__ import annotations

import faulthandler
import gc
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import rclpy
import rclpy.logging
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterException, InvalidParameterTypeException, InvalidParameterValueException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions, get_current_signal_handlers_options
from rclpy.timer import Timer
from rclpy.utilities import get_default_context
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from cugro_ros.core.tasks import TaskSpec
from cugro_ros.core.transition import TransitionLayout
from cugro_ros.ros.undeclared import UndeclaredParameterError, check_undeclared
from cugro_ros.runs.topology import (  # noqa: F401 (the topic names, re-exported: common.TASK_TOPIC ...)
    ACTION_TOPIC,
    CHECKPOINT_TOPIC,
    DATASET_TOPIC,
    EPISODE_TOPIC,
    OBS_TOPIC,
    TASK_TOPIC,
    TRANSITION_TOPIC,
)


def _reliable(depth: int, latched: bool) -> QoSProfile:
    """RELIABLE, KEEP_LAST `depth`; TRANSIENT_LOCAL when `latched` (a late joiner gets the last samples)."""
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


# Latched: a late joiner gets the last value (task spec, dataset/checkpoint announcements).
LATCHED_QOS = _reliable(1, latched=True)
# The dataset stream: nothing may be dropped. A reliable KEEP_LAST writer overwrites its oldest
# unacknowledged sample when a reader stalls; at depth 1000 a 0.1 s stall of the recorder lost
# messages at 20k/s, at 10000 none up to 25k/s (benchmarks/bench_recorder.py).
STREAM_QOS = _reliable(10000, latched=False)
# Latched announcements (dataset, checkpoint), read with a deeper queue than the publisher's depth 1: two
# announcements in a row must not overwrite each other before the callback takes them.
ANNOUNCEMENT_QOS = _reliable(10, latched=True)
# Control loop (observation/action): reliable so lockstep never stalls on a lost message.
CONTROL_QOS = _reliable(10, latched=False)
# Observations: reliable and latched with depth 1, so that an acting node that subscribes after the
# simulator published the observation it waits on still gets it (DDS replays it once: no duplicate).
# Compatible with CONTROL_QOS subscribers (they just get no replay).
OBSERVATION_QOS = _reliable(1, latched=True)
# /clock, as rclcpp::ClockQoS and rclpy's TimeSource subscription: best effort, latest only.
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE,
                       history=HistoryPolicy.KEEP_LAST)


def array_msg(values: np.ndarray | list[float], labels: list[tuple[str, int, int]] | None = None) -> Float64MultiArray:
    """A Float64MultiArray; `labels` are (label, size, stride) triples for `layout.dim` (as MultiArrayLayout
    defines them: stride = the number of values a step in that dimension spans)."""
    msg = Float64MultiArray()
    if labels:
        msg.layout.dim = [MultiArrayDimension(label=lab, size=int(size), stride=int(stride))
                          for lab, size, stride in labels]
    msg.data = np.asarray(values, dtype=np.float64).ravel().tolist()
    return msg


def transition_msg(layout: TransitionLayout, vector: np.ndarray) -> Float64MultiArray:
    return array_msg(vector, layout.dims())


def parse_transition(msg: Float64MultiArray) -> tuple[TransitionLayout, np.ndarray]:
    """Layout and flat vector of a received transition; raises ValueError on a malformed one."""
    layout = TransitionLayout.from_dims([(d.label, d.size, d.stride) for d in msg.layout.dim])
    vector = np.asarray(msg.data, dtype=np.float64)
    if vector.shape != (layout.width,):
        raise ValueError(f"transition has {vector.size} values, its layout says {layout.width}")
    return layout, vector


def task_msg(spec: TaskSpec) -> String:
    return String(data=spec.to_json())


def json_msg(payload: dict[str, Any]) -> String:
    return String(data=json.dumps(payload, sort_keys=True))


def wall_timer(node: Node, period_s: float, callback: Callable[[], Any]) -> Timer:
    """A timer on steady time. Housekeeping (polling, diagnostics, watchdogs, a realtime step) keeps its
    period under use_sim_time, when /clock may stand still: a paused or lockstep simulator's clock waits for
    the very nodes whose timers would wait for it. Stamps (recorder log time, headers) use the node's clock."""
    return node.create_timer(period_s, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def stamp_ns(node: Node) -> int:
    """Now on the node's clock, in ns: system time, or the simulator's /clock under use_sim_time (0 until the
    first /clock message arrives, as rclpy's clock reports it)."""
    return node.get_clock().now().nanoseconds


def diagnostic_status(node: Node, message: str, values: dict[str, Any], level: int = 0) -> DiagnosticArray:
    """One DiagnosticStatus named after the node (level 0 OK, 1 WARN, 2 ERROR).

    Every status carries the node's `pid`: a node restarted under the same name reports under the same
    hardware_id, and a report of the old process can still arrive after the new one's (seen once in CI: a
    restarted policy's first reports were followed by an old one's), so a monitor tells them apart by it.
    """
    values = {**values, "pid": os.getpid()}
    status = DiagnosticStatus(
        level=bytes([level]), name=node.get_fully_qualified_name(), message=message,
        hardware_id=node.get_name(), values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
    )
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    return array


# rclpy's refusals of a -p / --params-file value by a declared descriptor (range, type).
STARTUP_PARAMETER_ERRORS: tuple[type[Exception], ...] = (InvalidParameterException, InvalidParameterTypeException,
                                                         InvalidParameterValueException)


def run_node(name: str, make_node: Callable[[], Node], config_errors: tuple[type[Exception], ...],
             error_exit_code: int = 1, *, args: list[str] | None = None,
             error_label: str = "invalid configuration", init_kwargs: Mapping[str, Any] | None = None,
             make_executor: Callable[[], Executor] = SingleThreadedExecutor,
             keep_spinning: Callable[[Node], bool] | None = None,
             before_destroy: Callable[[Node], None] | None = None,
             exit_code: Callable[[Node | None], int] | None = None) -> int:
    """A node's `main()`: init, build the node, spin until SIGINT/SIGTERM, destroy it, shut down; the exit code.

    `keep_spinning(node)`: spin_once (0.1 s) while it and rclpy.ok() hold instead of executor.spin().
    A `config_errors` exception (a bad value given at start: -p / --params-file) is reported on stderr as
    "<name>: <error_label>: <message>", without a traceback, and gives `error_exit_code`; so is rclpy's
    refusal, while the node is built, of a value outside a declared range or of another type
    (`STARTUP_PARAMETER_ERRORS`), whatever `config_errors` lists.
    Shutdown race: on SIGINT/SIGTERM rclpy's handler shuts the context down, possibly while a callback is
    publishing (RCLError/InvalidHandle: "context is invalid") or while the executor takes a message
    (pybind's RuntimeError "Unable to convert call argument '0' to Python object", seen under load).
    A RuntimeError (RCLError and InvalidHandle are ones) that escapes spin() once the context is no
    longer ok, or after our SIGINT handler raised KeyboardInterrupt (raised inside pybind's conversion
    of a message being taken, it comes out as that RuntimeError, and rclpy's own handler may not have
    shut the context down yet: exit 1 with a traceback on Ctrl-C, once in CI), is part of shutdown:
    logged at debug level, exit as after a clean stop. Otherwise it propagates.
    `before_destroy(node)` runs before node.destroy_node(); `exit_code(node)` gives the code after a stop
    (default 0).
    A second SIGINT during the stop (`ros2 launch` sends one to each node after the terminal's Ctrl-C
    reached the whole process group) is ignored: it would raise KeyboardInterrupt inside destroy_node
    or a `before_destroy` that is finishing a file, and once `main()` returned it would kill the exiting
    process (exit -2). SIGINT stays ignored after run_node returns; SIGTERM and SIGKILL still end a stop
    that hangs.
    """
    _context_handle[0] = None
    _interrupt_raised[0] = False
    _rclpy_handles_sigint[0] = False
    _interrupt_once()
    node = None
    try:
        rclpy.init(args=args, **(init_kwargs or {}))
        _context_handle[0] = get_default_context().handle
        _rclpy_handles_sigint[0] = get_current_signal_handlers_options() in (SignalHandlerOptions.ALL,
                                                                             SignalHandlerOptions.SIGINT)
        # The executor before the node: building a node can take seconds (the policy imports torch and loads
        # its checkpoint), and an executor made after a Ctrl-C in that time fails half-built on the shut-down
        # context, which rclpy's Executor.__del__ then reported as a traceback ("Exception ignored").
        executor = make_executor()
        node = make_node()
        check_undeclared(node, args)    # a misspelt or foreign key is refused, not ignored
        executor.add_node(node)
        if keep_spinning is None:
            executor.spin()
        else:
            while rclpy.ok() and keep_spinning(node):
                executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (*config_errors, *STARTUP_PARAMETER_ERRORS, UndeclaredParameterError) as exc:
        if node is not None and not isinstance(exc, (*config_errors, UndeclaredParameterError)):
            raise                               # not a value given at start: a bug, with its traceback
        print(f"{name}: {error_label}: {exc}", file=sys.stderr)
        return error_exit_code
    except RuntimeError as exc:
        if rclpy.ok() and not _interrupt_raised[0]:
            raise
        rclpy.logging.get_logger(name).debug(f"{type(exc).__name__} while the context shut down: {exc}")
    finally:
        _stop_deadline.arm()
        # Ignored at the OS level before anything is torn down: a SIGINT arriving while the executor, the
        # node and the context are destroyed would otherwise run rclpy's C handler against guard conditions
        # being freed (a SIGINT burst segfaulted, exit -11, once in CI). rclpy's shutdown restores the handler
        # it chained to (ours, a no-op by then); it is ignored again after.
        _ignore_sigint()
        if node is not None:
            if before_destroy is not None:
                before_destroy(node)
            node.destroy_node()
        rclpy.try_shutdown()
        _ignore_sigint()
        _stop_deadline.cancel()
        exit_quickly()
    return exit_code(node) if exit_code is not None else 0


class _StopDeadline:
    """A stop that hangs is loud, not silent: `STOP_DEADLINE_S` after the stop began (the first SIGINT, or
    spin's end on SIGTERM / shutdown) the process prints every thread's stack and exits 1.

    faulthandler's watchdog is a C thread that needs neither the GIL nor the main thread, so it fires
    whatever holds them. Launch escalates to SIGTERM 5 s after its SIGINT and then kills: this comes
    first, and says where the node was. A node's stop takes well under a second
    (benchmarks/bench_node_stop.py); the deadline is only for one that cannot finish.
    """

    def __init__(self):
        self.armed = False

    def arm(self) -> None:
        if not self.armed:
            try:   # the process's stderr (fd 2), also where sys.stderr is replaced (pytest's capture)
                faulthandler.dump_traceback_later(STOP_DEADLINE_S, exit=True, file=sys.__stderr__)
            except (AttributeError, ValueError, OSError):   # no usable fd 2: no deadline
                return
            self.armed = True

    def cancel(self) -> None:
        if self.armed:
            faulthandler.cancel_dump_traceback_later()
            self.armed = False


STOP_DEADLINE_S = 4.0
_stop_deadline = _StopDeadline()


def exit_quickly() -> None:
    """Spare the exiting process the interpreter's last garbage collection of everything imported.

    Everything is closed by now; what is left is Python's finalisation, which with torch imported spends
    about 0.45 s of a node's stop collecting module objects that die with the process anyway (0.13 s with
    them frozen: benchmarks/bench_node_stop.py). atexit handlers and stream flushes still run.
    """
    gc.freeze()


# The default context's handle once run_node's rclpy.init() has returned (None before): what the SIGINT
# handler asks whether the context is up. Not rclpy.ok(): it takes get_default_context()'s and
# Context.ok()'s threading.Locks, which are not reentrant and which the main thread holds each time the
# executor asks context.ok(); a SIGINT handled right then waited on its own thread forever (a policy hung
# on Ctrl-C in CI; SIGTERM, which rclpy handles on a thread of its own, shut the context down but could
# not wake it). The handle's ok() is one C call, no lock.
_context_handle: list[Any] = [None]
# Whether the SIGINT handler raised its KeyboardInterrupt in this run_node: the RuntimeError it can turn
# into is then part of the stop, whether or not the context is down yet.
_interrupt_raised: list[bool] = [False]
# Whether this run_node's rclpy.init() installed rclpy's SIGINT handler (a node may ask for none).
_rclpy_handles_sigint: list[bool] = [False]
# How long the SIGINT handler waits for rclpy's handler thread to shut the context down (it takes
# microseconds; seconds only under heavy load) before it raises KeyboardInterrupt itself.
_CONTEXT_SHUTDOWN_WAIT_S = 2.0


def _interrupt_once() -> None:
    """The first SIGINT stops the node, later ones are ignored.

    Installed before rclpy.init() so that rclpy's C handler (which shuts the context down and wakes the
    executor) chains to it. The first SIGINT leaves the stop to that handler where it is installed and
    raises KeyboardInterrupt only where it is not (see `handler`). The handler itself decides, so no second
    SIGINT can slip in between the first one and a later `signal.signal(SIGINT, SIG_IGN)` (it did, under
    launch, in CI).
    """
    if threading.current_thread() is not threading.main_thread():
        return
    interrupted = False

    def handler(signum, frame):
        nonlocal interrupted
        if not interrupted:
            interrupted = True
            _stop_deadline.arm()
            # rclpy's own handler (chained ahead of this one) shuts the context down from a thread of its
            # own and wakes the executor, which then leaves spin (ExternalShutdownException, or an RCLError
            # run_node treats as shutdown). A KeyboardInterrupt raised here would land wherever Python
            # happens to be: inside that except clause (exit -2 in CI under load), inside pybind's
            # conversion of a message being taken (exit 1), inside a Future.__del__ run by the garbage
            # collector (printed as "Exception ignored", a traceback on Ctrl-C, in CI). So wait briefly for
            # rclpy's thread and raise only where nothing else stops the node: before rclpy.init(), with
            # rclpy's SIGINT handler not installed, or with the context still up after the wait.
            context = _context_handle[0]
            if context is not None and _rclpy_handles_sigint[0]:
                deadline = time.monotonic() + _CONTEXT_SHUTDOWN_WAIT_S
                while context.ok() and time.monotonic() < deadline:
                    time.sleep(0.005)
            if context is None or context.ok():
                _interrupt_raised[0] = True
                raise KeyboardInterrupt

    signal.signal(signal.SIGINT, handler)


def _ignore_sigint() -> None:
    """SIG_IGN from here on: Python's finalisation resets a Python-level handler to SIG_DFL (a SIGINT
    then would kill the exiting process, exit -2) but leaves an ignored signal ignored.

    A SIGINT that arrived just before the switch is reported by CPython as "Signal 2 ignored due to race
    condition" (an unraisable OSError): ignoring it is what we want, so it is not shown. The report can
    come well after signal.signal() returns (the C handler ran on another thread, and the main thread
    checks at its next bytecode: inside destroy_node, once in a test run), so the filter stays installed.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    if not isinstance(sys.unraisablehook, _HideIgnoredSigint):
        sys.unraisablehook = _HideIgnoredSigint(sys.unraisablehook)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _HideIgnoredSigint:
    """sys.unraisablehook that drops CPython's report of a SIGINT it ignored and passes on everything else."""

    MESSAGE = f"Signal {int(signal.SIGINT)} ignored due to race condition"

    def __init__(self, hook: Callable[[Any], object]):
        self.hook = hook

    def __call__(self, unraisable: Any) -> None:
        if not (isinstance(unraisable.exc_value, OSError) and str(unraisable.exc_value) == self.MESSAGE):
            self.hook(unraisable)

