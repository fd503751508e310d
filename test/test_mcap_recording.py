"""`Recording` (the recorder's ROS-free file logic): task switches, late transitions of the old
task, transitions before any task, resets, returns, rejected input, periodic chunk flushes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cugro_ros.core.data import cdr
from cugro_ros.core.data.mcap_io import dataset_info, read_dataset
from cugro_ros.core.data.recording import Recording, RecordingConfig
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.core.transition import TransitionLayout

SPECS = reference_tasks("halfcheetah_vel", 3)
LAYOUT = TransitionLayout(17, 6)
CDR = cdr.transition_cdr(LAYOUT)


def payloads(seq: range, tag: float) -> list[bytes]:
    """Serialized transitions with the given seq numbers; `tag` marks which task they belong to."""
    v = np.zeros((len(seq), LAYOUT.width))
    v[:, LAYOUT.offsets["seq"]] = list(seq)
    v[:, LAYOUT.offsets["step"]] = list(seq)
    v[:, LAYOUT.offsets["reward"]] = tag
    return [r.tobytes() for r in cdr.encode_transitions(CDR, v)]


def task(spec) -> bytes:
    return cdr.encode_string(spec.to_json())


def make(tmp_path: Path, **kw) -> tuple[Recording, list[dict]]:
    finished: list[dict] = []
    rec = Recording(RecordingConfig(output_dir=str(tmp_path), file_pattern="t{index}.mcap", **kw),
                    on_finished=finished.append)
    return rec, finished


def feed(rec: Recording, items: list[bytes], t0: int = 0) -> None:
    rec.on_transitions(items, list(range(t0, t0 + len(items))))


def test_late_transitions_of_the_old_task_go_to_its_file(tmp_path: Path):
    rec, finished = make(tmp_path)
    rec.on_task(task(SPECS[0]), 0)
    feed(rec, payloads(range(0, 10), tag=0.0))
    rec.on_task(task(SPECS[1]), 10)      # the new task's message overtook 5 old transitions
    feed(rec, payloads(range(10, 15), tag=0.0) + payloads(range(0, 4), tag=1.0))
    feed(rec, payloads(range(4, 8), tag=1.0))
    rec.close()
    a, b = read_dataset(tmp_path / "t0.mcap"), read_dataset(tmp_path / "t1.mcap")
    assert len(a) == 15 and np.all(a.rewards == 0.0) and list(a.step) == list(range(15))
    assert len(b) == 8 and np.all(b.rewards == 1.0) and list(b.step) == list(range(8))
    assert [f["transitions"] for f in finished] == [15, 8]
    assert rec.stats.received == rec.stats.written == 23


def test_drain_ends_on_timeout(tmp_path: Path):
    rec, finished = make(tmp_path, drain_timeout_s=0.5)
    rec.on_task(task(SPECS[0]), 0)
    feed(rec, payloads(range(0, 5), tag=0.0))
    rec.on_task(task(SPECS[1]), 5)
    rec.tick(now=1e12)  # long after the switch
    assert [f["transitions"] for f in finished] == [5]
    rec.close()


def test_transitions_before_any_task_wait_for_it(tmp_path: Path):
    rec, _ = make(tmp_path, max_pending=6)
    feed(rec, payloads(range(0, 8), tag=2.0))  # 2 too many: the oldest are dropped
    assert rec.stats.dropped_no_task == 2
    rec.on_task(task(SPECS[2]), 100)
    rec.close()
    ds = read_dataset(tmp_path / "t2.mcap")
    assert list(ds.step) == list(range(2, 8))


def test_a_task_without_transitions_leaves_no_file(tmp_path: Path):
    rec, finished = make(tmp_path)
    rec.on_task(task(SPECS[0]), 0)
    rec.on_task(task(SPECS[1]), 1)
    feed(rec, payloads(range(3), tag=1.0))
    rec.close()
    assert not (tmp_path / "t0.mcap").exists() and len(finished) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t1.mcap"]


def test_same_task_again_stays_in_its_file(tmp_path: Path):
    rec, _ = make(tmp_path)
    rec.on_task(task(SPECS[0]), 0)
    feed(rec, payloads(range(5), tag=0.0))
    rec.on_task(task(SPECS[0]), 5)  # a simulator reset re-publishes the spec; seq restarts
    feed(rec, payloads(range(5), tag=0.0), t0=6)
    rec.close()
    ds = read_dataset(tmp_path / "t0.mcap")
    assert len(ds) == 10 and ds.metadata["per_file"][0]["seq_resets"] == 1
    assert next(c["messages"] for c in dataset_info(tmp_path / "t0.mcap")["channels"] if c["topic"] == "/task") == 2


def test_returns_go_to_the_open_file_of_their_task(tmp_path: Path):
    rec, finished = make(tmp_path)
    rec.on_task(task(SPECS[0]), 0)
    feed(rec, payloads(range(5), tag=0.0))
    assert rec.on_returns(SPECS[0], 10.0, -2.0)
    rec.on_task(task(SPECS[1]), 5)
    feed(rec, payloads(range(3), tag=1.0))
    assert not rec.on_returns(SPECS[0], 11.0, -2.0)  # its file is finished: refused, logged
    assert "no longer open" in rec.stats.last_error
    rec.close()
    assert (finished[0]["behavior_return"], finished[0]["random_return"]) == (10.0, -2.0)
    assert read_dataset(tmp_path / "t0.mcap").behavior_return == 10.0


def test_malformed_input_is_counted_and_skipped(tmp_path: Path):
    rec, _ = make(tmp_path)
    rec.on_task(b"\x00\x01\x00\x00garbage", 0)
    rec.on_task(cdr.encode_string('{"family": "halfcheetah_vel", "index": 0, "params": {}}'), 0)
    assert rec.stats.rejected_tasks == 2 and rec.current is None
    rec.on_task(task(SPECS[0]), 1)
    good = payloads(range(6), tag=0.0)
    other = cdr.encode_transitions(cdr.transition_cdr(TransitionLayout(16, 8)), np.zeros((1, 46)))[0].tobytes()
    feed(rec, good[:3] + [b"\x00\x01\x00\x00short", other] + good[3:])
    rec.close()
    assert rec.stats.rejected == 2 and rec.stats.written == 6
    assert len(read_dataset(tmp_path / "t0.mcap")) == 6


def test_flush_period_closes_the_open_chunk(tmp_path: Path):
    rec, _ = make(tmp_path, chunk_transitions=1000, flush_period_s=0.1)
    rec.on_task(task(SPECS[0]), 0)
    feed(rec, payloads(range(10), tag=0.0))
    path = tmp_path / "t0.mcap"
    size = path.stat().st_size
    rec.tick(now=1e12)
    assert path.stat().st_size > size  # the chunk with 10 transitions is on disk now
    rec.close()
    assert dataset_info(path)["chunks"] == 1
