"""Checkpoints: round trip, refusal of bad ones, atomic writes, resume after a kill between phases."""

import json
import shutil

import numpy as np
import pytest
import torch

from cugro_ros.core.cugro import checkpoint as ckpt
from cugro_ros.core.cugro.checkpoint import CheckpointError
from cugro_ros.core.cugro.config import load_config
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.policy import CuGROPolicy, UnknownTaskError
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.runs.trainer import ContinualTrainer, completed_checkpoints, config_differences, latest_checkpoint

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def datasets():
    return [scripted_dataset(s, 300, seed=i) for i, s in enumerate(reference_tasks("halfcheetah_vel", 2))]


@pytest.fixture(scope="module")
def trained(tmp_path_factory, datasets):
    out = tmp_path_factory.mktemp("run")
    paths = ContinualTrainer(load_config("test"), "cugro", out).run(datasets)
    return out, paths


def _same_weights(a, b):
    assert a.keys() == b.keys()
    for name in a:
        assert a[name].keys() == b[name].keys()
        for key in a[name]:
            assert torch.equal(a[name][key], b[name][key]), f"{name}.{key} differs"


def test_round_trip(trained, datasets):
    out, paths = trained
    assert [p.name for p in paths] == ["task_00", "task_01"]
    assert latest_checkpoint(out) == paths[-1] and list(completed_checkpoints(out)) == [0, 1]
    assert not list(out.glob("*.partial")) and not list(out.glob(".*"))     # no phase or temp dirs left
    manifest = json.loads((paths[-1] / "manifest.json").read_text())
    assert manifest["format"] == "cugro-checkpoint" and manifest["version"] == 1 and manifest["method"] == "cugro"
    assert [t["spec"]["params"] for t in manifest["tasks"]] == [d.spec.params for d in datasets]
    assert set(manifest["history"][-1]["phases"]) == {"replay", "state", "behavior", "relabel", "critic"}
    assert all("seconds" in s for s in manifest["history"][-1]["phases"].values())
    learner, progress = CuGROLearner.from_checkpoint(paths[-1])
    assert progress is None and learner.num_tasks == 2
    weights = {name: torch.load(paths[-1] / f"{name}.pt", weights_only=True)
               for name in ("behavior", "state", "critic")}
    _same_weights(learner.weights(), weights)
    for a, b in zip(learner.records, manifest["tasks"], strict=True):
        assert a.state_norm.to_dict() == b["state_normalizer"] and a.returns.to_dict() == b["return_stats"]
    # the same checkpoint and seed act the same
    p1, p2 = CuGROPolicy.from_checkpoint(paths[-1], seed=3), CuGROPolicy.from_checkpoint(paths[-1], seed=3)
    obs = datasets[1].obs[:4]
    np.testing.assert_array_equal(p1.act_batch(obs, 1), p2.act_batch(obs, 1))
    assert p1.act(obs[0], 0).shape == (datasets[0].act_dim,)
    with pytest.raises(UnknownTaskError, match="task index 2 has not been learned"):
        p1.act(obs[0], 2)
    with pytest.raises(UnknownTaskError):
        p1.act(obs[0], -1)


def _copy(trained, tmp_path):
    src = trained[1][-1]
    dst = tmp_path / "ckpt"
    shutil.copytree(src, dst)
    return dst


def test_wrong_version_is_refused(trained, tmp_path):
    path = _copy(trained, tmp_path)
    manifest = json.loads((path / "manifest.json").read_text())
    manifest["version"] = 99
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match=r"manifest.json: format version 99 is not supported"):
        CuGROLearner.from_checkpoint(path)
    manifest["format"] = "something-else"
    (path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="format is 'something-else'"):
        CuGROLearner.from_checkpoint(path)


def test_missing_file_is_refused(trained, tmp_path):
    path = _copy(trained, tmp_path)
    (path / "critic.pt").unlink()
    with pytest.raises(CheckpointError, match=r"missing file .*ckpt/critic.pt"):
        CuGROLearner.from_checkpoint(path)
    shutil.rmtree(path)
    with pytest.raises(CheckpointError, match="does not exist"):
        CuGROLearner.from_checkpoint(path)


def test_shape_mismatch_is_refused(trained, tmp_path):
    path = _copy(trained, tmp_path)
    sd = torch.load(path / "behavior.pt", weights_only=True)
    key = next(iter(sd))
    sd[key] = torch.zeros(3, 3)
    torch.save(sd, path / "behavior.pt")
    with pytest.raises(CheckpointError, match=rf"behavior.pt: tensor shapes do not match .*'{key}' has shape \[3, 3\]"):
        CuGROLearner.from_checkpoint(path)
    # a manifest that describes another architecture than its weight files
    path2 = _copy(trained, tmp_path / "b")
    manifest = json.loads((path2 / "manifest.json").read_text())
    manifest["config"]["critic"]["hidden_dim"] = 8
    (path2 / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match=r"critic.pt: does not fit the model built from its manifest"):
        CuGROLearner.from_checkpoint(path2)


class Payload:
    """A pickled object: what a hostile weight file carries instead of tensors."""


def _one_line_refusal(path, file) -> str:
    with pytest.raises(CheckpointError) as err:
        CuGROLearner.from_checkpoint(path)
    text = str(err.value)
    assert len(text.splitlines()) == 1 and str(file) in text and "cannot be loaded safely" in text, text
    assert "weights_only" not in text and "False" not in text, text   # never PyTorch's advice to unpickle
    return text


def test_pickled_objects_are_refused(trained, tmp_path):
    path = _copy(trained, tmp_path)
    torch.save({"w": torch.zeros(1), "evil": Payload()}, path / "critic.pt")
    text = _one_line_refusal(path, path / "critic.pt")
    assert "pickled Python object" in text and "Payload" in text, text


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_damaged_weight_file_is_refused_in_one_line(trained, tmp_path, damage):
    path = _copy(trained, tmp_path)
    data = (path / "behavior.pt").read_bytes()
    (path / "behavior.pt").write_bytes(data[:len(data) // 2] if damage == "truncated" else b"\x00garbage" * 50)
    text = _one_line_refusal(path, path / "behavior.pt")
    assert "not a complete PyTorch file" in text or "truncated" in text or "damaged" in text, text


def test_a_failed_write_leaves_the_old_checkpoint(trained, tmp_path, monkeypatch):
    path = _copy(trained, tmp_path)
    learner, _ = CuGROLearner.from_checkpoint(path)
    before = (path / "manifest.json").read_text()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(ckpt.torch, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        ckpt.write_checkpoint(path, learner.manifest(), learner.weights())
    assert (path / "manifest.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ckpt"]              # no temp dir left behind
    CuGROLearner.from_checkpoint(path)


class Killed(Exception):
    pass


@pytest.mark.parametrize("kill_after", ["replay", "behavior", "relabel"])
def test_resume_after_a_kill_between_phases(trained, datasets, tmp_path, kill_after):
    out = tmp_path / "run"

    def kill(learner, progress, partial):
        if progress.position == 1 and progress.phases_done[-1] == kill_after:
            raise Killed

    with pytest.raises(Killed):
        ContinualTrainer(load_config("test"), "cugro", out).run(datasets, on_phase=kill)
    partial = out / "task_01.partial"
    assert partial.is_dir() and (out / "task_00").is_dir() and not (out / "task_01").exists()
    manifest = json.loads((partial / "manifest.json").read_text())
    assert manifest["kind"] == "partial" and manifest["progress"]["phases_done"][-1] == kill_after
    resumed = []
    paths = ContinualTrainer(load_config("test"), "cugro", out).run(
        datasets, on_phase=lambda lrn, prog, p: resumed.append(prog.phases_done[-1]))
    assert resumed[0] != "replay" and kill_after not in resumed    # started after the killed phase
    assert not partial.exists()
    a, _ = CuGROLearner.from_checkpoint(paths[-1])
    b, _ = CuGROLearner.from_checkpoint(trained[1][-1])            # the uninterrupted run
    _same_weights(a.weights(), b.weights())


def test_resume_refuses_another_config_method_or_dataset(trained, datasets):
    out, _ = trained
    with pytest.raises(CheckpointError, match=r"different config \(differs in critic.steps\)"):
        ContinualTrainer(load_config("test", {"critic.steps": 3}), "cugro", out).run(datasets)
    with pytest.raises(CheckpointError, match="trained with method 'cugro', this run uses 'oracle'"):
        ContinualTrainer(load_config("test"), "oracle", out).run(datasets)
    with pytest.raises(CheckpointError, match="learned task 0 from another dataset"):
        ContinualTrainer(load_config("test"), "cugro", out).run([datasets[1], datasets[0]])
    # settings that do not change what is learned may differ (already complete: nothing retrained)
    paths = ContinualTrainer(load_config("test", {"log_every": 3, "acting.steps": 2}), "cugro", out).run(datasets)
    assert [p.name for p in paths] == ["task_00", "task_01"]


def test_config_differences_ignores_steps_only_where_both_use_the_same_epochs():
    # loading refuses a steps beside epochs, but a checkpoint written before that may hold one
    a = load_config("test", {"behavior.epochs": 5.0}).to_dict()       # the file's behavior.steps (30) is moot
    b = {**a, "behavior": {**a["behavior"], "steps": 9}}
    assert config_differences(a, b) == []                            # steps is moot under epochs
    c = {**b, "behavior": {**b["behavior"], "epochs": 6.0}}
    assert config_differences(a, c) == ["behavior.epochs", "behavior.steps"]
    d = load_config("test", {"critic.steps": 3}).to_dict()            # no epochs: steps counts
    assert config_differences(load_config("test").to_dict(), d) == ["critic.steps"]
    e = load_config("test", {"behavior.epochs": 5.0, "replay.steps": 3}).to_dict()
    assert config_differences(a, e) == ["replay.steps"]              # replay has no epochs


def test_a_baseline_resumes_under_replay_and_state_settings_it_never_reads():
    """Moving the replay sampler's steps must not invalidate finetune or oracle checkpoints (they never
    generate), while cugro (state model and replay) and noise (pseudo actions use replay.*) refuse."""
    from cugro_ros.runs.run_dir import incompatibility

    base = load_config("test").to_dict()
    moved = load_config("test", {"replay.steps": 3, "state.steps": 5}).to_dict()
    for method in ("finetune", "oracle", "multitask"):
        assert incompatibility("run", method, base, method, moved) is None, method
    assert "replay.steps" in incompatibility("run", "cugro", base, "cugro", moved)
    assert "state.steps" in incompatibility("run", "cugro", base, "cugro", moved)
    noise = incompatibility("run", "noise", base, "noise", moved)
    assert "replay.steps" in noise and "state.steps" not in noise
    distilled = load_config("test", {"behavior.distill": True}).to_dict()   # acts on generated rows only
    for method in ("finetune", "oracle", "multitask"):
        assert incompatibility("run", method, base, method, distilled) is None, method
    for method in ("cugro", "noise"):
        assert "behavior.distill" in incompatibility("run", method, base, method, distilled), method
    critic = load_config("test", {"critic.steps": 3}).to_dict()    # what a baseline does read still counts
    assert "critic.steps" in incompatibility("run", "finetune", base, "finetune", critic)


def test_the_learner_ledger_is_reconciled_with_the_checkpoints(tmp_path):
    """runs/run_dir.load_ledger: the checkpoints are the truth; an unreadable ledger is named and rebuilt."""
    from cugro_ros.runs.run_dir import LEDGER, load_ledger, save_ledger

    assert load_ledger(tmp_path) == ([], [], [])
    spec = {"family": "hopper_vel", "index": 0}
    queued = {"paths": ["/d/task000.mcap"], "spec": spec, "source": "announcement"}
    save_ledger(tmp_path, [{"position": 0, "spec": spec, "paths": [], "checkpoint": "gone"}], [queued])
    learned, pending, problems = load_ledger(tmp_path)
    assert (learned, pending, problems) == ([], [queued], [])   # no task_00/ on disk: nothing is learned
    (tmp_path / LEDGER).write_text("{not json")
    learned, pending, problems = load_ledger(tmp_path)
    assert (learned, pending) == ([], []) and len(problems) == 1 and LEDGER in problems[0], problems


def test_a_run_written_before_a_config_section_existed_is_still_continued(trained, tmp_path):
    """A manifest whose config lacks sections added since (one_pass, acting.candidates: as the previous version
    wrote it) is read with their defaults: the learner node's check lets a run of the same config continue it."""
    from cugro_ros.runs.run_dir import incompatibility, stored_run

    run = tmp_path / "run"
    shutil.copytree(trained[0], run)
    for manifest_path in run.glob("task_*/manifest.json"):
        manifest = json.loads(manifest_path.read_text())
        manifest["config"].pop("one_pass")
        manifest["config"]["acting"].pop("candidates")
        manifest_path.write_text(json.dumps(manifest))
    method, stored = stored_run(run)
    assert stored["one_pass"]["enabled"] is False and stored["acting"]["candidates"] == "diffusion"
    assert incompatibility(run, method, stored, "cugro", load_config("test").to_dict()) is None
    problem = incompatibility(run, method, stored, "cugro", load_config("test", {"one_pass.enabled": True}).to_dict())
    assert problem and "one_pass.enabled" in problem
