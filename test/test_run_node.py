"""common.run_node, the `main()` every node shares: exit codes, configuration errors, the shutdown race."""

from __future__ import annotations

import os
import signal
import time

import pytest
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.node import Node
from std_msgs.msg import String

from cugro_ros.ros import common


class BadValue(ValueError):
    pass


class Racer(Node):
    """Its timer shuts the context down (what rclpy's SIGTERM handler does) and then publishes, or fails
    as a message take interrupted by the signal does (`take`), or fails with the context still ok."""

    def __init__(self, shutdown_first: bool = True, race: str = "publish"):
        super().__init__("racer")
        self.shutdown_first, self.race = shutdown_first, race
        self.pub = self.create_publisher(String, "race", 10)
        self.create_timer(0.01, self._tick)
        self.events: list[str] = []

    def _tick(self) -> None:
        if self.shutdown_first:
            rclpy.shutdown()
            if self.race == "take":   # what take_message raised when SIGINT landed in it (pipeline test, CI)
                raise RuntimeError("Unable to convert call argument '0' to Python object")
            self.pub.publish(String(data="late"))  # RCLError: publisher's context is invalid
        else:
            raise RCLError("a real failure while the context is fine")

    def destroy_node(self) -> None:
        self.events.append("destroy")
        super().destroy_node()


def test_the_publish_after_shutdown_race_is_a_clean_stop_and_steps_run_in_order():
    nodes: list[Racer] = []

    def make() -> Racer:
        nodes.append(Racer())
        return nodes[-1]

    code = common.run_node("racer", make, (BadValue,), 3, before_destroy=lambda node: node.events.append("before"),
                           exit_code=lambda node: 7 if node is nodes[0] else 8)
    assert code == 7
    assert nodes[0].events == ["before", "destroy"]
    assert not rclpy.ok()


def test_a_runtime_error_from_a_take_after_shutdown_is_a_clean_stop():
    assert common.run_node("racer", lambda: Racer(race="take"), (BadValue,), 3) == 0
    assert not rclpy.ok()


class InterruptedTake(Node):
    """Ctrl-C handled inside a message take: pybind's conversion of the message turns the KeyboardInterrupt
    our handler raised into RuntimeError "Unable to convert call argument '0' ..." (the launch-file test in
    CI, simulator exit 1). rclpy's own handler is not installed here, so the context stays ok throughout,
    as it still was in CI when the error reached run_node."""

    def __init__(self):
        super().__init__("interrupted_take")
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(2.0)                  # the Python-level handler runs in here
        except KeyboardInterrupt:
            raise RuntimeError("Unable to convert call argument '0' to Python object") from None
        raise AssertionError("the SIGINT never reached the handler")


def test_a_runtime_error_from_a_take_our_sigint_interrupted_is_a_clean_stop():
    from rclpy.signals import SignalHandlerOptions

    code = common.run_node("interrupted_take", InterruptedTake, (BadValue,), 3,
                           init_kwargs={"signal_handler_options": SignalHandlerOptions.NO})
    assert code == 0
    assert not rclpy.ok()


def test_an_rcl_error_while_the_context_is_ok_still_propagates():
    with pytest.raises(RCLError, match="real failure"):
        common.run_node("racer", lambda: Racer(shutdown_first=False), (BadValue,), 3)
    assert not rclpy.ok()  # shut down on the way out all the same


def test_a_configuration_error_is_one_stderr_line_and_its_exit_code(capsys):
    def make() -> Node:
        raise BadValue("horizon must be >= 0, got -1")

    code = common.run_node("thing", make, (BadValue,), 3, error_label="invalid parameter")
    assert code == 3
    assert capsys.readouterr().err == "thing: invalid parameter: horizon must be >= 0, got -1\n"
    assert not rclpy.ok()


def test_keep_spinning_stops_the_spin_once_loop():
    calls = []

    def keep(node: Node) -> bool:
        calls.append(node.get_name())
        return len(calls) < 3

    assert common.run_node("idle", lambda: Node("idle"), (BadValue,), keep_spinning=keep) == 0
    assert calls == ["idle"] * 3



BURST = """
import sys, time
from rclpy.node import Node
from cugro_ros.ros import common

class Slow(Node):
    def destroy_node(self):
        time.sleep(0.2)        # a stop that takes a while (the recorder finishes a file here)
        super().destroy_node()

def ready(node):
    print("spinning", flush=True)
    return True

code = common.run_node("burst", lambda: Slow("burst"), (ValueError,), keep_spinning=ready)
print("returned", code, flush=True)
sys.exit(code)
"""


@pytest.mark.parametrize("attempt", range(3))
def test_a_burst_of_sigints_through_the_stop_is_a_clean_exit(attempt):
    # launch sends a second SIGINT after the terminal's; in CI one landed between the first
    # KeyboardInterrupt and the point where the old code began to ignore SIGINT (exit -2, traceback).
    # From another process, as launch sends them: Ctrl-C, then SIGINTs every few microseconds.
    import os
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-c", BURST], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    assert proc.stdout.readline() == "spinning\n"
    end = time.monotonic() + 0.6
    while time.monotonic() < end and proc.poll() is None:
        try:
            os.kill(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            break
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0 and "Traceback" not in err, (proc.returncode, err[-2000:])
    assert "returned 0" in out


HELD_LOCKS = """
import os, signal, sys, time
from rclpy import utilities
from rclpy.node import Node
from cugro_ros.ros import common

class Interrupted(Node):
    def __init__(self):
        super().__init__("held")
        self.create_timer(0.05, self.tick)

    def tick(self):
        # Ctrl-C handled while this thread holds the locks rclpy.ok() takes: where the executor's spin
        # loop is each time it asks context.ok().
        context = utilities.get_default_context()
        with utilities.g_context_lock, context._lock:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.3)

code = common.run_node("held", Interrupted, (ValueError,))
print("returned", code, flush=True)
sys.exit(code)
"""


def test_a_sigint_handled_while_the_context_lock_is_held_still_stops_the_node():
    # The SIGINT handler asked rclpy.ok(), which waits on those (not reentrant) locks: the policy node
    # hung on Ctrl-C in CI, and SIGTERM could not end it either. The handler must take no lock.
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", HELD_LOCKS], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise AssertionError("the node deadlocked on a SIGINT handled while it held the context's lock") from None
    assert proc.returncode == 0 and "Traceback" not in err, (proc.returncode, err[-2000:])
    assert "returned 0" in out


IN_A_FINALIZER = """
import os, signal, sys, time
from rclpy.node import Node
from cugro_ros.ros import common

class Dropped:
    def __del__(self):
        # Ctrl-C handled while the garbage collector runs a finalizer (rclpy's Future.__del__ in CI): an
        # exception raised in here cannot propagate; Python prints it as "Exception ignored in ...".
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.5)
        print("finalizer done", flush=True)

class Collecting(Node):
    def __init__(self):
        super().__init__("collecting")
        self.create_timer(0.05, self.tick)

    def tick(self):
        Dropped()

code = common.run_node("collecting", Collecting, (ValueError,))
print("returned", code, flush=True)
sys.exit(code)
"""


def test_a_sigint_handled_inside_a_finalizer_stops_the_node_without_a_traceback():
    # The handler raised KeyboardInterrupt wherever Python was; inside a finalizer it was printed as an
    # ignored exception with its traceback (the outside-clients test, CI). rclpy's handler stops the node.
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", IN_A_FINALIZER], capture_output=True, text=True, timeout=60,
                          start_new_session=True)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, (proc.returncode, proc.stderr[-2000:])
    assert "finalizer done" in proc.stdout and "returned 0" in proc.stdout


def test_the_ignored_sigint_report_stays_hidden_after_the_switch_and_other_reports_pass(monkeypatch):
    # CPython reports a SIGINT tripped just before SIG_IGN when the main thread next checks signals, which
    # can be after signal.signal() returned (the C handler ran on another thread, descheduled under load):
    # the burst test printed "OSError: Signal 2 ignored due to race condition" from inside destroy_node.
    import sys
    import types

    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)
    previous = signal.getsignal(signal.SIGINT)
    try:
        common._ignore_sigint()
        common._ignore_sigint()                 # run_node switches twice; the filter is not stacked
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        race = types.SimpleNamespace(exc_value=OSError("Signal 2 ignored due to race condition"))
        other = types.SimpleNamespace(exc_value=OSError("Signal 15 ignored due to race condition"))
        failure = types.SimpleNamespace(exc_value=RuntimeError("a finalizer failed"))
        for unraisable in (race, other, failure):
            sys.unraisablehook(unraisable)
        assert seen == [other, failure]
        assert sys.unraisablehook.hook == seen.append
    finally:
        signal.signal(signal.SIGINT, previous)
