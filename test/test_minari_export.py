"""`cugro dataset export --format minari` (core/data/minari_export.py) with the real minari package:
a recorded MCAP dataset read back with `minari.load_dataset` equals the file, exactly."""

import json
import os
from dataclasses import replace

import numpy as np
import pytest
import torch

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.data import DatasetError
from cugro_ros.core.data.mcap_io import read_dataset, write_dataset
from cugro_ros.core.data.minari_export import MinariExportError, export_minari, split_episodes, validate_dataset_id

minari = pytest.importorskip("minari")
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Two real collected tasks (120 steps, horizon 50: two full episodes and one cut at 20 steps), plus a
    file of task 0's first 100 transitions (complete episodes only)."""
    out = tmp_path_factory.mktemp("collect")
    assert cugro_main(["collect", "--family", "halfcheetah_vel", "--tasks", "2", "--profile", "test", "--steps", "120",
                       "--warmup-steps", "40", "--horizon", "50", "--out", str(out), "--seed", "3"]) == 0
    cut, other = out / "task000_halfcheetah_vel.mcap", out / "task001_halfcheetah_vel.mcap"
    full = read_dataset(cut)
    keep = slice(0, 100)
    sliced = replace(full, **{k: getattr(full, k)[keep] for k in ("obs", "actions", "rewards", "next_obs", "terminated",
                                                                  "truncated", "episode", "step")})
    complete = write_dataset(out / "complete.mcap", sliced)
    return {"complete": complete, "cut": cut, "other": other}


def _episodes(dataset_id):
    data = minari.load_dataset(dataset_id)
    return data, list(data.iterate_episodes())


def _export(root, dataset_id, *files):
    return cugro_main(["dataset", "export", "--format", "minari", "--output", dataset_id, "--minari-root", str(root),
                       *map(str, files)])


def test_minari_dataset_equals_the_mcap(recorded, tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    root = tmp_path / "minari"
    assert _export(root, "cugro/halfcheetah_vel-task000-v0", recorded["complete"]) == 0
    out, err = capsys.readouterr()
    assert "2 episodes" in out and "warning" not in err
    assert "MINARI_DATASETS_PATH" not in os.environ           # --minari-root is set only for the export
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ds = read_dataset(recorded["complete"])
    data, episodes = _episodes("cugro/halfcheetah_vel-task000-v0")
    assert len(episodes) == data.total_episodes == len(np.unique(ds.episode)) == 2 and data.total_steps == len(ds)
    obs = np.concatenate([ep.observations[:-1] for ep in episodes])
    next_obs = np.concatenate([ep.observations[1:] for ep in episodes])
    assert obs.dtype == ds.obs.dtype == np.float64 and np.array_equal(obs, ds.obs)
    assert np.array_equal(next_obs, ds.next_obs)
    for name, ours in (("actions", ds.actions), ("rewards", ds.rewards), ("terminations", ds.terminated),
                       ("truncations", ds.truncated)):
        theirs = np.concatenate([getattr(ep, name) for ep in episodes])
        assert theirs.dtype == ours.dtype and np.array_equal(theirs, ours), name
    assert all(ep.truncations[-1] for ep in episodes)         # the recording's own time-limit ends
    meta = data.storage.metadata
    assert meta["cugro_task_spec"] == ds.spec.to_dict() and meta["cugro_task_spec"]["env_id"] == "HalfCheetah-v5"
    assert meta["cugro_task_spec"]["params"] == {"goal_velocity": ds.spec.params["goal_velocity"]}
    assert [f["name"] for f in meta["cugro_source"]["files"]] == ["complete.mcap"]
    assert meta["cugro_source"]["behavior_return"] == ds.behavior_return
    assert (meta["ref_min_score"], meta["ref_max_score"]) == (ds.random_return, ds.behavior_return)
    assert ds.spec.describe() in meta["description"] and meta["cugro_export"]["truncated_by_export"] == []
    assert data.spec.observation_space.dtype == np.float64 and data.spec.action_space.shape == (6,)
    json.dumps(meta["cugro_task_spec"])


def test_concatenated_files_and_the_cut_episode(recorded, tmp_path, monkeypatch, capsys):
    root = tmp_path / "minari"
    files = [recorded["complete"], recorded["cut"]]
    ds = read_dataset(files)
    assert not (ds.terminated[-1] or ds.truncated[-1])        # the collection stopped mid-episode
    assert _export(root, "cugro/two-files-v1", *files) == 0
    err = capsys.readouterr().err
    assert "warning: episode 4 (20 steps) exported with its last step marked truncated" in err
    assert "stopped mid-episode" in err
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    data, episodes = _episodes("cugro/two-files-v1")
    assert [len(ep) for ep in episodes] == [50, 50, 50, 50, 20]
    assert np.array_equal(np.concatenate([ep.observations[:-1] for ep in episodes]), ds.obs)
    assert np.array_equal(np.concatenate([ep.rewards for ep in episodes]), ds.rewards)
    assert np.array_equal(np.concatenate([ep.terminations for ep in episodes]), ds.terminated)
    truncations = np.concatenate([ep.truncations for ep in episodes])
    assert np.array_equal(truncations[:-1], ds.truncated[:-1]) and truncations[-1]
    assert data.storage.metadata["cugro_export"]["truncated_by_export"] == [4]
    last = list(data.storage.get_episode_metadata([4]))[0]
    assert last["cugro_truncated_by_export"] and last["cugro_source_file"] == "task000_halfcheetah_vel.mcap"
    assert [f["name"] for f in data.storage.metadata["cugro_source"]["files"]] == ["complete.mcap",
                                                                                    "task000_halfcheetah_vel.mcap"]


@pytest.mark.parametrize("bad", ["hc", "hc-v0", "cugro/hc", "cugro/hc.npz", "cugro/h c-v0", "/hc-v0"])
def test_bad_dataset_id_is_refused(recorded, tmp_path, capsys, bad):
    assert _export(tmp_path / "minari", bad, recorded["complete"]) == 1
    assert "is not a Minari dataset id: expected NAMESPACE/NAME-vVERSION" in capsys.readouterr().err
    assert not (tmp_path / "minari").exists()
    with pytest.raises(MinariExportError):
        validate_dataset_id(bad)
    assert validate_dataset_id("cugro/sub/hc-v3") == ("cugro/sub", "hc", 3)


def test_refusals_write_nothing(recorded, tmp_path, capsys):
    root = tmp_path / "minari"
    assert _export(root, "cugro/mixed-v0", recorded["complete"], recorded["other"]) == 1
    err = capsys.readouterr().err
    assert "task001_halfcheetah_vel.mcap holds task halfcheetah_vel[1]" in err and "one task's files" in err
    assert not (root / "cugro" / "mixed-v0").exists()
    assert _export(root, "cugro/once-v0", recorded["complete"]) == 0
    assert _export(root, "cugro/once-v0", recorded["complete"]) == 1
    assert "already exists" in capsys.readouterr().err
    # npz stays the default, and --minari-root is refused there
    assert cugro_main(["dataset", "export", str(recorded["complete"]), "-o", str(tmp_path / "c.npz")]) == 0
    assert (tmp_path / "c.npz").exists()
    assert cugro_main(["dataset", "export", str(recorded["complete"]), "-o", str(tmp_path / "d.npz"),
                       "--minari-root", str(root)]) == 2


def test_non_finite_values_are_refused_naming_the_file(recorded, tmp_path):
    ds = read_dataset(recorded["complete"])
    ds.rewards[7] = np.nan
    with pytest.raises(DatasetError, match=r"complete\.mcap: transition 7 has rewards=nan"):
        export_minari(ds, "cugro/nan-v0", root=tmp_path / "minari")
    ds = read_dataset([recorded["complete"], recorded["cut"]])
    ds.next_obs[130, 3] = np.inf
    with pytest.raises(DatasetError, match=r"task000_halfcheetah_vel\.mcap: transition 30 has next_obs=inf"):
        export_minari(ds, "cugro/inf-v0", root=tmp_path / "minari")
    assert not (tmp_path / "minari").exists()


def test_a_gap_inside_an_episode_ends_it_truncated(recorded):
    ds = read_dataset(recorded["complete"])
    keep = np.ones(len(ds), dtype=bool)
    keep[20] = False                                           # one transition lost in episode 0
    gapped = replace(ds, **{k: getattr(ds, k)[keep] for k in ("obs", "actions", "rewards", "next_obs", "terminated",
                                                              "truncated", "episode", "step")},
                     metadata={**ds.metadata, "per_file": [{**ds.metadata["per_file"][0], "transitions": 99}]})
    episodes = split_episodes(gapped)
    assert [(e.start, e.stop) for e in episodes] == [(0, 20), (20, 49), (49, 99)]
    assert "broken after" in episodes[0].incomplete and not episodes[1].incomplete and not episodes[2].incomplete
