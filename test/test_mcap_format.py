"""The bytes of the format: message definitions and hashes, CDR against rclpy, rosbag2's MCAP
requirements (profile, schemas, channel metadata, summary, statistics, message indexes)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from cugro_ros.core.data import cdr, msg_defs
from cugro_ros.core.data.dataset import Dataset
from cugro_ros.core.data.dataset_format import STREAM_QOS, TASK_QOS, parse_qos_yaml, qos_yaml, write_dataset
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.core.transition import TransitionLayout

SHARE = Path(__file__).resolve().parents[1] / ".venv" / "share" / "std_msgs" / "msg"
needs_share = pytest.mark.skipif(not SHARE.is_dir(), reason="std_msgs share directory of the pip ROS wheels")


@needs_share
@pytest.mark.parametrize("type_name", sorted(msg_defs.MSG_TEXT))
def test_message_texts_are_the_installed_ones(type_name: str):
    assert msg_defs.MSG_TEXT[type_name] == (SHARE / f"{type_name.split('/')[-1]}.msg").read_text()


@needs_share
@pytest.mark.parametrize("type_name", sorted(msg_defs.TYPE_HASH))
def test_type_hashes_are_the_installed_ones(type_name: str):
    hashes = json.loads((SHARE / f"{type_name.split('/')[-1]}.json").read_text())["type_hashes"]
    assert msg_defs.TYPE_HASH[type_name] == next(h["hash_string"] for h in hashes if h["type_name"] == type_name)


def test_schema_text_has_nested_definitions_in_rosbag2_order():
    text = msg_defs.schema_text(msg_defs.FLOAT64_MULTI_ARRAY)
    parts = text.split("\n" + "=" * 80 + "\n")
    assert parts[0] == msg_defs.MSG_TEXT[msg_defs.FLOAT64_MULTI_ARRAY]
    assert parts[1] == "MSG: std_msgs/MultiArrayLayout\n" + msg_defs.MSG_TEXT["std_msgs/msg/MultiArrayLayout"]
    assert parts[2] == "MSG: std_msgs/MultiArrayDimension\n" + msg_defs.MSG_TEXT["std_msgs/msg/MultiArrayDimension"]
    assert msg_defs.schema_text(msg_defs.STRING) == msg_defs.MSG_TEXT[msg_defs.STRING]


@pytest.mark.parametrize("dims", [(17, 6), (11, 3), (27, 8), (1, 1)])
def test_cdr_matches_rclpy_serialization(dims):
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Float64MultiArray

    from cugro_ros.ros.common import transition_msg

    layout = TransitionLayout(*dims)
    c = cdr.transition_cdr(layout)
    values = np.random.default_rng(0).standard_normal((4, layout.width))
    ours = cdr.encode_transitions(c, values)
    meaningful = np.concatenate([c.mask, np.ones(8 * layout.width, dtype=bool)])
    for row, v in zip(ours, values, strict=True):
        theirs = np.frombuffer(serialize_message(transition_msg(layout, v)), dtype=np.uint8)
        assert theirs.shape == row.shape
        np.testing.assert_array_equal(theirs[meaningful], row[meaningful])  # padding may differ (uninitialised)
        assert cdr.parse_transition_header(theirs.tobytes()).header == c.header
        back = deserialize_message(row.tobytes(), Float64MultiArray)
        np.testing.assert_array_equal(np.array(back.data), v)
        assert [(d.label, d.size, d.stride) for d in back.layout.dim] == layout.dims()
    np.testing.assert_array_equal(cdr.decode_transitions(c, ours), values)


def test_the_layout_is_a_one_dimensional_multiarray_and_legacy_files_still_read(tmp_path):
    """Writers publish one dim (size = stride = width, the label naming the fields); a file recorded with the
    earlier per-field dims (offset in `stride`) still reads to the same values; a label that does not name the
    fields, or a size that disagrees with it, is refused with the reason."""
    layout = TransitionLayout(17, 6)
    assert layout.dims() == [("seq,episode,step,obs:17,action:6,reward,next_obs:17,terminated,truncated", 46, 46)]
    assert TransitionLayout.from_dims(layout.dims()) == layout == TransitionLayout.from_dims(layout.legacy_dims())
    for bad, reason in [([("seq,episode,step,obs:17,action:6,reward,next_obs:17", 44, 44)], "does not name"),
                        ([(layout.label, 46, 1)], "does not match"), ([("obs:x", 1, 1)], "name or name:length"),
                        ([("seq", 1, 0), ("obs", 17, 3)], "neither one dimension")]:
        with pytest.raises(ValueError, match=reason):
            TransitionLayout.from_dims(bad)
    values = np.random.default_rng(1).standard_normal((5, layout.width))
    legacy = cdr.transition_cdr(layout, layout.legacy_dims())
    rows = cdr.encode_transitions(legacy, values)
    parsed = cdr.parse_transition_header(rows[0].tobytes())
    assert parsed.layout == layout and parsed.header == legacy.header != cdr.transition_cdr(layout).header
    np.testing.assert_array_equal(cdr.decode_transitions(parsed, rows), values)


def test_cdr_string_matches_rclpy():
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    for text in ("", "abc", '{"family": "hopper_vel", "é": 1}'):
        assert cdr.encode_string(text) == serialize_message(String(data=text))
        assert cdr.decode_string(serialize_message(String(data=text))) == text


def test_cdr_rejects_malformed_messages():
    layout = TransitionLayout(11, 3)
    c = cdr.transition_cdr(layout)
    good = cdr.encode_transitions(c, np.zeros((1, layout.width)))[0].tobytes()
    with pytest.raises(cdr.CdrError, match="big-endian"):
        cdr.parse_transition_header(b"\x00\x00" + good[2:])
    with pytest.raises(cdr.CdrError, match="bytes"):
        cdr.parse_transition_header(good[:-8])
    renamed = good.replace(b"reward", b"rewarf")
    with pytest.raises(cdr.CdrError, match="does not name the fields"):
        cdr.parse_transition_header(renamed)
    rows = cdr.encode_transitions(c, np.zeros((3, layout.width)))
    rows[2, 12] ^= 0xFF  # inside the first label
    with pytest.raises(cdr.CdrError, match="transition 2"):
        cdr.decode_transitions(c, rows)
    rows = cdr.encode_transitions(c, np.zeros((3, layout.width)))
    rows[:, ~np.concatenate([c.mask, np.ones(8 * layout.width, bool)])] = 0xAB  # padding is ignored
    assert cdr.decode_transitions(c, rows).shape == (3, layout.width)


def test_qos_yaml_round_trip_and_rosbag2_integer_form():
    profiles = parse_qos_yaml(qos_yaml([TASK_QOS, STREAM_QOS]))
    assert [(p["history"], p["depth"], p["reliability"], p["durability"]) for p in profiles] == [
        ("keep_last", 1, "reliable", "transient_local"), ("keep_last", 10000, "reliable", "volatile")]
    assert profiles[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    old = parse_qos_yaml("- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n  liveliness: 1\n")
    assert (old[0]["history"], old[0]["reliability"], old[0]["durability"]) == ("keep_last", "best_effort",
                                                                                "transient_local")


def test_file_has_everything_rosbag2_needs(tmp_path: Path):
    spec = reference_tasks("swimmer_dir", 1)[0]
    n = 1500
    rng = np.random.default_rng(0)
    ds = Dataset(spec, rng.standard_normal((n, 8)), rng.uniform(-1, 1, (n, 2)), rng.standard_normal(n),
                 rng.standard_normal((n, 8)), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.int64),
                 np.arange(n, dtype=np.int64))
    path = write_dataset(tmp_path / "s.mcap", ds, chunk_transitions=500)
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header, summary = reader.get_header(), reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        count = sum(1 for _ in reader.iter_messages())
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {s.name for s in summary.schemas.values()} == {msg_defs.STRING, msg_defs.FLOAT64_MULTI_ARRAY}
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert parse_qos_yaml(channel.metadata["offered_qos_profiles"])
        assert channel.metadata["topic_type_hash"] == msg_defs.TYPE_HASH[summary.schemas[channel.schema_id].name]
    assert summary.statistics.message_count == n + 1 == count
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) == 4
    assert all(ci.compression == "zstd" and ci.message_index_offsets for ci in summary.chunk_indexes)
    assert json.loads(metadata["cugro_task"]["task_spec"]) == spec.to_dict()
    assert metadata["cugro_dataset"]["transitions"] == str(n)
    layout = [list(d) for d in TransitionLayout(8, 2).dims()]
    assert json.loads(metadata["cugro_dataset"]["transition_layout"]) == layout
