"""Dataset files: write_dataset -> read_dataset round trips, and third-party readers agree."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cugro_ros.core.data.dataset import Dataset, DatasetError
from cugro_ros.core.data.mcap_io import dataset_info, read_dataset, write_dataset
from cugro_ros.core.simulation import TaskSimulator
from cugro_ros.core.tasks import reference_tasks

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "step")


def rollout_dataset(spec, n: int, seed: int = 0) -> Dataset:
    """A real MuJoCo rollout with uniform random actions, as a Dataset."""
    sim = TaskSimulator(spec, seed=seed)
    rng = np.random.default_rng(seed)
    ts = [sim.step(rng.uniform(sim.action_low, sim.action_high)) for _ in range(n)]
    sim.close()
    return Dataset(
        spec=spec, obs=np.array([t.obs for t in ts]), actions=np.array([t.action for t in ts]),
        rewards=np.array([t.reward for t in ts]), next_obs=np.array([t.next_obs for t in ts]),
        terminated=np.array([t.terminated for t in ts]), truncated=np.array([t.truncated for t in ts]),
        episode=np.array([t.episode for t in ts], dtype=np.int64), step=np.array([t.step for t in ts], dtype=np.int64),
        behavior_return=-12.5, random_return=-300.25, metadata={"collector": "test", "steps": n},
    )


def random_dataset(spec, n: int, obs_dim: int, act_dim: int, seed: int = 0) -> Dataset:
    rng = np.random.default_rng(seed)
    return Dataset(spec, rng.standard_normal((n, obs_dim)), rng.uniform(-1, 1, (n, act_dim)), rng.standard_normal(n),
                   rng.standard_normal((n, obs_dim)), rng.random(n) < 0.02, rng.random(n) < 0.02,
                   np.arange(n, dtype=np.int64) // 50, np.arange(n, dtype=np.int64) % 50)


def assert_same(a: Dataset, b: Dataset) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)


@pytest.fixture(scope="module")
def hopper_ds() -> Dataset:
    return rollout_dataset(reference_tasks("hopper_vel", 2)[1], 600, seed=3)


def test_round_trip_real_rollout(tmp_path: Path, hopper_ds: Dataset):
    path = write_dataset(tmp_path / "hopper.mcap", hopper_ds, chunk_transitions=128)
    back = read_dataset(path)
    assert back.spec == hopper_ds.spec
    assert_same(back, hopper_ds)
    assert back.behavior_return == -12.5 and back.random_return == -300.25
    assert back.metadata["per_file"][0]["seq_gaps"] == 0
    assert back.metadata["per_file"][0]["seq_range"] == [0, len(hopper_ds) - 1]
    json.dumps(back.metadata)  # plain JSON, so it can travel on with the dataset
    info = dataset_info(path)
    assert info["transitions"] == len(hopper_ds)
    assert info["chunks"] == -(-(len(hopper_ds) + 1) // 128)  # the task message shares the first chunk
    assert info["metadata"]["cugro_dataset"]["obs_dim"] == 11
    assert info["metadata"]["cugro_dataset"]["user_metadata"] == {"collector": "test", "steps": 600}


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_compressions_round_trip(tmp_path: Path, compression: str):
    spec = reference_tasks("halfcheetah_vel", 1)[0]
    ds = random_dataset(spec, 2500, 17, 6, seed=1)
    path = write_dataset(tmp_path / f"{compression}.mcap", ds, compression=compression, chunk_transitions=700)
    assert dataset_info(path)["compression"] == [compression]
    assert_same(read_dataset(path), ds)


def test_several_files_concatenate_in_order(tmp_path: Path):
    spec = reference_tasks("halfcheetah_vel", 1)[0]
    a, b = random_dataset(spec, 300, 17, 6, seed=1), random_dataset(spec, 200, 17, 6, seed=2)
    pa, pb = write_dataset(tmp_path / "a.mcap", a), write_dataset(tmp_path / "b.mcap", b)
    both = read_dataset([pa, pb])
    assert len(both) == 500
    np.testing.assert_array_equal(both.obs[:300], a.obs)
    np.testing.assert_array_equal(both.obs[300:], b.obs)
    assert both.metadata["files"] == [str(pa), str(pb)]


def test_files_of_different_tasks_are_refused(tmp_path: Path):
    s0, s1 = reference_tasks("halfcheetah_vel", 2)
    pa = write_dataset(tmp_path / "a.mcap", random_dataset(s0, 50, 17, 6))
    pb = write_dataset(tmp_path / "b.mcap", random_dataset(s1, 50, 17, 6))
    with pytest.raises(DatasetError, match=r"b\.mcap holds task halfcheetah_vel\[1\]"):
        read_dataset([pa, pb])


def test_existing_file_is_not_overwritten(tmp_path: Path):
    spec = reference_tasks("halfcheetah_vel", 1)[0]
    path = write_dataset(tmp_path / "a.mcap", random_dataset(spec, 10, 17, 6))
    with pytest.raises(FileExistsError):
        write_dataset(path, random_dataset(spec, 10, 17, 6))
    write_dataset(path, random_dataset(spec, 20, 17, 6), overwrite=True)
    assert len(read_dataset(path)) == 20


def test_rosbags_anyreader_decodes_the_same_values(tmp_path: Path, hopper_ds: Dataset):
    from rosbags.highlevel import AnyReader

    path = write_dataset(tmp_path / "hopper.mcap", hopper_ds, chunk_transitions=100)
    ours = read_dataset(path)
    rows, tasks = [], []
    with AnyReader([path]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics == {"/task": "std_msgs/msg/String", "/transition": "std_msgs/msg/Float64MultiArray"}
        # rosbags parses the channels' offered_qos_profiles as rosbag2 writes them
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert (qos["/task"].durability.name, qos["/task"].depth) == ("TRANSIENT_LOCAL", 1)
        assert (qos["/transition"].reliability.name, qos["/transition"].depth) == ("RELIABLE", 10000)
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/transition":
                # a one-dimensional array as MultiArrayLayout defines it, the label naming the fields
                (dim,) = msg.layout.dim
                assert dim.label.split(",")[:4] == ["seq", "episode", "step", "obs:11"] and msg.layout.data_offset == 0
                assert dim.size == dim.stride == len(msg.data)
                rows.append(msg.data)
            else:
                tasks.append(msg.data)
    assert tasks == [ours.spec.to_json()]
    _assert_rows_match(np.array(rows), ours)


def test_mcap_ros2_decoder_decodes_the_same_values(tmp_path: Path, hopper_ds: Dataset):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = write_dataset(tmp_path / "hopper.mcap", hopper_ds, chunk_transitions=100)
    ours = read_dataset(path)
    rows, tasks = [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic == "/transition":
                rows.append(msg.data)
            else:
                tasks.append(msg.data)
    assert tasks == [ours.spec.to_json()]
    _assert_rows_match(np.array(rows), ours)


def _assert_rows_match(rows: np.ndarray, ds: Dataset) -> None:
    od, ad = ds.obs_dim, ds.act_dim
    assert rows.shape == (len(ds), 2 * od + ad + 6)
    np.testing.assert_array_equal(rows[:, 1], ds.episode)
    np.testing.assert_array_equal(rows[:, 2], ds.step)
    np.testing.assert_array_equal(rows[:, 3:3 + od], ds.obs)
    np.testing.assert_array_equal(rows[:, 3 + od:3 + od + ad], ds.actions)
    np.testing.assert_array_equal(rows[:, 3 + od + ad], ds.rewards)
    np.testing.assert_array_equal(rows[:, 4 + od + ad:4 + 2 * od + ad], ds.next_obs)
    np.testing.assert_array_equal(rows[:, -2].astype(bool), ds.terminated)
    np.testing.assert_array_equal(rows[:, -1].astype(bool), ds.truncated)
