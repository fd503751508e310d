"""Every kind of bad dataset file fails with a DatasetError that names the file and the problem;
no partial array is returned."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cugro_ros.core.data import cdr, msg_defs
from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.data.dataset_format import DatasetWriter
from cugro_ros.core.data.mcap_io import dataset_info, read_dataset
from cugro_ros.core.data.mcap_writer import McapWriter
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.core.transition import TransitionLayout

SPEC = reference_tasks("hopper_vel", 1)[0]
LAYOUT = TransitionLayout(11, 3)


def vectors(n: int, layout: TransitionLayout = LAYOUT) -> np.ndarray:
    v = np.random.default_rng(0).standard_normal((n, layout.width))
    o = layout.offsets
    v[:, o["seq"]] = np.arange(n)
    v[:, o["episode"]] = 0
    v[:, o["step"]] = np.arange(n)
    v[:, o["terminated"]] = v[:, o["truncated"]] = 0
    return v


def good_file(path: Path, n: int = 300, chunk: int = 100) -> Path:
    w = DatasetWriter(path, SPEC, chunk_transitions=chunk)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(n)), 1000 + np.arange(n))
    w.finish()
    return path


def test_good_file_reads(tmp_path: Path):
    assert len(read_dataset(good_file(tmp_path / "ok.mcap"))) == 300


def test_a_file_recorded_with_the_earlier_per_field_layout_reads_the_same(tmp_path: Path):
    """Files recorded before the one-dimensional layout (one dim per field, offset in `stride`) stay readable."""
    w = DatasetWriter(tmp_path / "legacy.mcap", SPEC, chunk_transitions=100)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT, LAYOUT.legacy_dims()), vectors(250)),
                 1000 + np.arange(250))
    w.finish()
    legacy, current = read_dataset(tmp_path / "legacy.mcap"), read_dataset(good_file(tmp_path / "now.mcap", 250))
    for field in ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "step"):
        np.testing.assert_array_equal(getattr(legacy, field), getattr(current, field))


def test_not_an_mcap_file(tmp_path: Path):
    path = tmp_path / "notes.mcap"
    path.write_text("obs,action,reward\n1,2,3\n")
    with pytest.raises(DatasetError, match=r"notes\.mcap is not an MCAP file"):
        read_dataset(path)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(DatasetError, match=r"empty\.mcap is not an MCAP file"):
        read_dataset(empty)
    with pytest.raises(DatasetError, match=r"missing\.mcap: cannot open"):
        read_dataset(tmp_path / "missing.mcap")


def test_missing_transition_channel(tmp_path: Path):
    path = tmp_path / "nochan.mcap"
    w = McapWriter(path)
    sid = w.register_schema(msg_defs.STRING, "ros2msg", msg_defs.schema_text(msg_defs.STRING).encode())
    cid = w.register_channel("/task", "cdr", sid, {})
    w.add_message(cid, 1, cdr.encode_string(SPEC.to_json()))
    w.finish()
    with pytest.raises(DatasetError, match=r"nochan\.mcap lacks the expected channel '/transition'"):
        read_dataset(path)


def test_schema_mismatch(tmp_path: Path):
    path = tmp_path / "schema.mcap"
    w = McapWriter(path)
    sid = w.register_schema(msg_defs.STRING, "ros2msg", msg_defs.schema_text(msg_defs.STRING).encode())
    w.add_message(w.register_channel("/task", "cdr", sid, {}), 1, cdr.encode_string(SPEC.to_json()))
    w.add_message(w.register_channel("/transition", "cdr", sid, {}), 2, cdr.encode_string("not a transition"))
    w.finish()
    with pytest.raises(DatasetError, match=r"schema\.mcap: schema mismatch on channel '/transition': "
                                           r"std_msgs/msg/String, expected std_msgs/msg/Float64MultiArray"):
        read_dataset(path)


def test_wrong_profile(tmp_path: Path):
    path = tmp_path / "profile.mcap"
    McapWriter(path, profile="ros1").finish()
    with pytest.raises(DatasetError, match=r"profile\.mcap has MCAP profile 'ros1'"):
        read_dataset(path)


def test_dimension_mismatch_with_the_metadata(tmp_path: Path):
    path = tmp_path / "dims.mcap"
    w = DatasetWriter(path, SPEC)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(10)), np.arange(10))
    w.finish({"obs_dim": 17})
    with pytest.raises(DatasetError, match=r"dims\.mcap: dimension mismatch: transitions have obs_dim=11, "
                                           r"the cugro_dataset record says 17"):
        read_dataset(path)


def test_dimension_mismatch_between_files(tmp_path: Path):
    a = good_file(tmp_path / "a.mcap", 20)
    other = TransitionLayout(12, 3)
    w = DatasetWriter(tmp_path / "b.mcap", SPEC)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(other), vectors(10, other)), np.arange(10))
    w.finish()
    with pytest.raises(DatasetError, match=r"b\.mcap: dimension mismatch: obs/act dims 12/3, .*a\.mcap has 11/3"):
        read_dataset([a, tmp_path / "b.mcap"])


def test_layout_change_inside_a_file(tmp_path: Path):
    path = tmp_path / "layout.mcap"
    w = McapWriter(path, profile="ros2")
    s1 = w.register_schema(msg_defs.STRING, "ros2msg", b"")
    s2 = w.register_schema(msg_defs.FLOAT64_MULTI_ARRAY, "ros2msg", b"")
    w.add_message(w.register_channel("/task", "cdr", s1, {}), 0, cdr.encode_string(SPEC.to_json()))
    ch = w.register_channel("/transition", "cdr", s2, {})
    w.add_messages(ch, np.arange(5), cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(5)))
    w.flush()
    other = TransitionLayout(10, 5)  # the same width: only the header tells them apart
    assert other.width == LAYOUT.width
    w.add_messages(ch, 5 + np.arange(5), cdr.encode_transitions(cdr.transition_cdr(other), vectors(5, other)))
    w.finish()
    with pytest.raises(DatasetError, match=r"layout\.mcap: from transition 5: transition 0 .*different layout"):
        read_dataset(path)


def test_unfinished_file_tells_to_recover(tmp_path: Path):
    path = tmp_path / "killed.mcap"
    w = DatasetWriter(path, SPEC, chunk_transitions=50)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(120)), np.arange(120))
    w.abandon()  # what kill -9 leaves: closed chunks on disk, no summary, no footer
    for fn in (read_dataset, dataset_info):
        with pytest.raises(DatasetError, match=r"killed\.mcap is not a finished MCAP file.*"
                                               r"Run `cugro dataset recover .*killed\.mcap`"):
            fn(path)


def test_truncated_file_tells_to_recover(tmp_path: Path):
    path = good_file(tmp_path / "cut.mcap")
    data = path.read_bytes()
    path.write_bytes(data[:len(data) * 2 // 3])
    with pytest.raises(DatasetError, match=r"cut\.mcap is not a finished MCAP file.*recover"):
        read_dataset(path)


def test_corrupted_chunk_fails_its_crc(tmp_path: Path):
    path = good_file(tmp_path / "crc.mcap", chunk=100)
    info_chunks = dataset_info(path)["chunks"]
    assert info_chunks == 4
    data = bytearray(path.read_bytes())
    with open(path, "rb") as f:
        from mcap.reader import make_reader

        second = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    data[second.chunk_start_offset + second.chunk_length - 100] ^= 0x01  # inside the compressed records
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=rf"crc\.mcap: chunk at byte {second.chunk_start_offset} "
                                           r"(fails its CRC check|does not decompress)"):
        read_dataset(path)


def test_file_mixing_tasks(tmp_path: Path):
    path = tmp_path / "mixed.mcap"
    other = reference_tasks("hopper_vel", 2)[1]
    w = DatasetWriter(path, SPEC)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(10)), np.arange(10))
    w.write_task(cdr.encode_string(other.to_json()))
    w.finish()
    with pytest.raises(DatasetError, match=r"mixed\.mcap mixes tasks: task message 1 is hopper_vel\[1\]"):
        read_dataset(path)


def test_invalid_task_spec(tmp_path: Path):
    path = tmp_path / "spec.mcap"
    w = DatasetWriter(path, SPEC)
    w.write_task(cdr.encode_string('{"family": "hopper_vel", "index": 0, "params": {"goal_velocity": 7.0}}'))
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(10)), np.arange(10))
    w.finish()
    with pytest.raises(DatasetError, match=r"spec\.mcap: the task spec is invalid: .*goal_velocity=7\.0"):
        read_dataset(path)


def test_no_transitions(tmp_path: Path):
    path = tmp_path / "none.mcap"
    w = DatasetWriter(path, SPEC)
    w.write_task()
    w.finish()
    with pytest.raises(DatasetError, match=r"none\.mcap holds no transitions"):
        read_dataset(path)


def test_bad_flag_values(tmp_path: Path):
    v = vectors(10)
    v[4, LAYOUT.offsets["terminated"]] = 0.5
    path = tmp_path / "flags.mcap"
    w = DatasetWriter(path, SPEC)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), v), np.arange(10))
    w.finish()
    with pytest.raises(DatasetError, match=r"flags\.mcap: transition 4 has terminated=0\.5"):
        read_dataset(path)


@pytest.mark.parametrize("field, index, value, shown", [
    ("reward", 0, 3.5e38, r"reward=3\.5e\+38: has a value beyond float32's range"),
    ("next_obs", 2, np.nan, r"next_obs=nan: contains NaN or inf"),
    ("obs", 0, -np.inf, r"obs=-inf: contains NaN or inf"),
    ("seq", 0, 1e300, r"seq=1e\+300: must be a whole number")], ids=["reward-overflow", "next_obs-nan", "obs-inf",
                                                                    "seq-huge"])
def test_values_no_model_can_take_name_the_transition(tmp_path: Path, field, index, value, shown):
    v = vectors(10)
    v[6, LAYOUT.offsets[field] + index] = value
    path = tmp_path / "values.mcap"
    w = DatasetWriter(path, SPEC)
    w.write_task()
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), v), np.arange(10))   # trusted path: unchecked
    w.finish()
    with pytest.raises(DatasetError, match=rf"values\.mcap: transition 6 has {shown}"):
        read_dataset(path)


def test_the_recording_path_refuses_and_counts_rows_with_such_values(tmp_path: Path):
    """What arrives over DDS (`write_raw`, the recorder's path) is checked row by row: the bad rows are
    refused and counted, the rest is written, and the finished file loads."""
    v = vectors(10)
    v[3, LAYOUT.offsets["reward"]] = np.nan
    v[7, LAYOUT.offsets["obs"]] = -1e300
    rows = cdr.encode_transitions(cdr.transition_cdr(LAYOUT), v)
    path = tmp_path / "recorded.mcap"
    w = DatasetWriter(path, SPEC)
    w.write_task()
    assert w.write_raw([r.tobytes() for r in rows], np.arange(10)) == 2
    assert "obs" in w.last_error or "reward" in w.last_error
    w.finish()
    data = read_dataset(path)
    assert len(data) == 8 and np.all(np.isfinite(data.rewards)) and np.all(np.abs(data.obs) < 1e30)


def test_writer_refuses_rows_of_another_layout(tmp_path: Path):
    w = DatasetWriter(tmp_path / "w.mcap", SPEC)
    w.write_rows(cdr.encode_transitions(cdr.transition_cdr(LAYOUT), vectors(3)), np.arange(3))
    other = TransitionLayout(12, 2)
    with pytest.raises(DatasetError, match="do not match the layout"):
        w.write_rows(cdr.encode_transitions(cdr.transition_cdr(other), vectors(3, other)), np.arange(3))
    w.abandon()


def test_dataset_shape_errors_name_the_field():
    with pytest.raises(DatasetError, match="'actions' has 3 rows"):
        Dataset(SPEC, np.zeros((4, 11)), np.zeros((3, 3)), np.zeros(4), np.zeros((4, 11)), np.zeros(4, bool),
                np.zeros(4, bool), np.zeros(4, np.int64), np.zeros(4, np.int64))
