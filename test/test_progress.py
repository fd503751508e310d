"""core/progress.py: the one progress reporter. Off a terminal a bar is lines (count, percent, rate over
the last interval, postfix, ETA) to a sink; a closed bar writes its last line once; `info` goes to the
same sink; a disabled log writes nothing."""

from __future__ import annotations

import io
import re

import pytest

from cugro_ros.core import progress as progress_mod
from cugro_ros.core.progress import LineBar, ProgressLog, duration


class _Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_line_bar_reports_count_rate_postfix_and_eta(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(progress_mod.time, "perf_counter", clock)
    lines: list[str] = []
    log = ProgressLog(sink=lines.append, every_s=10.0)
    bar = log.bar(1000, "task 0", unit="steps")
    assert isinstance(bar, LineBar)
    with bar:
        clock.now += 5.0
        bar.update(100)                 # within the period: nothing yet
        assert lines == []
        clock.now += 5.0
        bar.set_postfix(ep_return=-12.5, updates=40)
        bar.update(100)                 # 200 steps in 10 s: 20 steps/s, 800 left: 40 s
        clock.now += 2.0
        bar.update(300)                 # 300 in 2 s: a faster phase
    assert lines[0] == "[task 0] 200/1000 steps (20%), 20 steps/s, ep_return=-12.5, updates=40, ETA 0m40s"
    assert re.fullmatch(r"\[task 0\] 500/1000 steps \(50%\), 150 steps/s, .*ETA 0m03s", lines[1]), lines
    assert len(lines) == 2               # the close wrote the last line once
    bar.close()
    assert len(lines) == 2
    log.info("phase done")
    assert lines[-1] == "phase done"


def test_a_disabled_log_and_a_terminal_log():
    lines: list[str] = []
    quiet = ProgressLog(enabled=False, sink=lines.append)
    with quiet.bar(10, "x") as bar:
        bar.update(10)
    quiet.info("nothing")
    assert lines == []

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    assert not isinstance(ProgressLog(stream=Tty()).bar(5, "y"), LineBar)          # tqdm on a terminal
    assert isinstance(ProgressLog(stream=io.StringIO()).bar(5, "y"), LineBar)     # lines into a file
    with pytest.raises(ValueError, match="bars must be"):
        ProgressLog(bars="fancy")


@pytest.mark.parametrize("seconds,text", [(0, "0m00s"), (65, "1m05s"), (7380, "2h03m"), (float("inf"), "?")])
def test_duration(seconds, text):
    assert duration(seconds) == text
