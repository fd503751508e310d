"""In-process collection (runs/collect.py, `cugro collect`): the dataset is the agent's real stream."""

import json

import numpy as np
import pytest
import torch

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.data import DatasetError
from cugro_ros.core.simulation import TaskSimulator
from cugro_ros.core.tasks import TaskSpec, reference_tasks
from cugro_ros.runs.collect import (
    CollectConfig,
    ConfigError,
    collect_task,
    collect_tasks,
    collection_metadata,
    load_dataset,
    load_profile,
    save_dataset,
    task_seed,
)

torch.set_num_threads(1)


def _tiny(**changes) -> CollectConfig:
    return load_profile("test").replace(**changes)


@pytest.fixture(scope="module")
def cheetah_dataset():
    spec = TaskSpec("halfcheetah_vel", 0, {"goal_velocity": 0.5}, horizon=50)
    return collect_task(spec, _tiny(steps=160, warmup_steps=60), seed=7)


def test_dataset_is_a_replay_of_the_recorded_actions(cheetah_dataset):
    d = cheetah_dataset
    assert len(d) == 160 and d.metadata["agent"] == "td3" and d.metadata["updates"] == 101
    sim = TaskSimulator(d.spec, seed=7)
    for i in range(len(d)):
        t = sim.step(d.actions[i])
        np.testing.assert_array_equal(t.obs, d.obs[i])
        np.testing.assert_array_equal(t.next_obs, d.next_obs[i])
        assert (t.reward, t.terminated, t.truncated, t.episode, t.step) == (
            d.rewards[i], d.terminated[i], d.truncated[i], d.episode[i], d.step[i])
    assert d.truncated.sum() == 3 and list(d.episode[[0, 50, 159]]) == [0, 1, 3]


def test_reference_returns_are_recorded(cheetah_dataset):
    d = cheetah_dataset
    meta = d.metadata
    assert np.isfinite(d.behavior_return) and np.isfinite(d.random_return)
    assert len(meta["behavior_returns"]) == len(meta["random_returns"]) == 2
    assert d.behavior_return == pytest.approx(np.mean(meta["behavior_returns"]))
    assert d.behavior_return != d.random_return
    assert meta["hyperparameters"]["policy_delay"] == 2 and meta["seed"] == 7 and meta["wall_time_s"] > 0
    assert all(meta[k] > 0 for k in ("steps_per_s", "warmup_steps_per_s", "learning_steps_per_s"))
    json.dumps(meta)  # JSON-serialisable as stored


def test_same_seed_same_dataset(cheetah_dataset):
    again = collect_task(cheetah_dataset.spec, _tiny(steps=160, warmup_steps=60), seed=7)
    np.testing.assert_array_equal(again.actions, cheetah_dataset.actions)
    assert again.behavior_return == cheetah_dataset.behavior_return


def test_save_and_load_round_trip(tmp_path, cheetah_dataset):
    path = save_dataset(cheetah_dataset, tmp_path)
    assert path.name == "task000_halfcheetah_vel.mcap" and [p.name for p in tmp_path.iterdir()] == [path.name]
    back = load_dataset(path)
    assert back.spec == cheetah_dataset.spec
    for name in ("obs", "actions", "rewards", "next_obs", "terminated", "truncated", "episode", "step"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cheetah_dataset, name))
        assert getattr(back, name).dtype == getattr(cheetah_dataset, name).dtype
    assert (back.behavior_return, back.random_return) == (cheetah_dataset.behavior_return,
                                                          cheetah_dataset.random_return)
    assert collection_metadata(path) == json.loads(json.dumps(cheetah_dataset.metadata))
    assert back.metadata["agent"] == "td3"
    save_dataset(cheetah_dataset, tmp_path)  # a second collection of the task replaces the file


def test_bad_dataset_files_are_named(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file")
    with pytest.raises(DatasetError, match="junk.mcap"):
        load_dataset(junk)


def test_profiles(tmp_path):
    assert load_profile("cpu").steps == 25_000 and load_profile("paper").steps == 1_000_000
    assert load_profile("demo").name == "demo"
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: 10\nwarmup: 5\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: unknown key 'warmup'"):
        load_profile(bad)
    bad.write_text("steps: 10\nsac: {lr: 0.1}\n")
    with pytest.raises(ConfigError, match="bad.yaml: 'sac'.*unknown sac hyperparameter"):
        load_profile(bad)
    bad.write_text("steps: ten\n")
    with pytest.raises(ConfigError, match="'steps' must be an integer"):
        load_profile(bad)
    with pytest.raises(ConfigError, match="unknown collection profile 'nope'.*known: .*cpu"):
        load_profile("nope")


def test_a_warmup_longer_than_the_run_is_refused(tmp_path):
    """warmup_steps past steps would have no effect (every step a warm-up step): refused naming both, from a file
    and from an override of the profile's steps (`cugro collect --steps`, the collector's steps_per_task)."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("steps: 100\nwarmup_steps: 200\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: warmup_steps=200 has no effect past steps=100"):
        load_profile(bad)
    with pytest.raises(ConfigError, match=r"^collection profile 'cpu' with steps=2000: warmup_steps=5000 has no effect "
                                          r"past steps=2000.*set warmup_steps <= steps$"):
        load_profile("cpu").replace(steps=2000)
    assert load_profile("cpu").replace(steps=2000, warmup_steps=2000).warmup_steps == 2000   # all random: allowed


def test_sac_families_and_parallel_jobs_match_in_process(tmp_path):
    specs = reference_tasks("hopper_vel", 2, horizon=40)
    config = _tiny(steps=90, warmup_steps=40, eval_episodes=1)
    results = collect_tasks(specs, config, base_seed=3, out_dir=tmp_path, jobs=2)
    assert [r["agent"] for r in results] == ["sac", "sac"]
    for spec, result in zip(specs, results, strict=True):
        from_file = load_dataset(result["path"])
        direct = collect_task(spec, config, seed=3)
        np.testing.assert_array_equal(from_file.actions, direct.actions)
        np.testing.assert_array_equal(from_file.rewards, direct.rewards)
        assert from_file.spec == spec and from_file.metadata["seed"] == 3
        assert from_file.metadata["agent_seed"] == task_seed(3, spec.index) == 3 + 100_000 * spec.index


def test_cli_collect_writes_one_file_per_task(tmp_path, capsys):
    rc = cugro_main(["collect", "--family", "halfcheetah_vel", "--tasks", "2", "--profile", "test", "--steps", "60",
                     "--warmup-steps", "30", "--horizon", "30", "--out", str(tmp_path), "--seed", "1"])
    assert rc == 0
    files = sorted(p.name for p in tmp_path.iterdir())
    assert files == ["task000_halfcheetah_vel.mcap", "task001_halfcheetah_vel.mcap"]
    d = load_dataset(tmp_path / files[1])
    assert len(d) == 60 and d.spec.params == {"goal_velocity": 0.45} and d.metadata["profile"] == "test"
    assert "behavior return" in capsys.readouterr().out
    assert cugro_main(["collect", "--family", "nope", "--out", str(tmp_path)]) == 2
