"""Evaluation: episodes with batched acting, the continual metrics against a hand computation, reports, CLI."""

import json

import numpy as np
import pytest
import torch

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.cugro.config import load_config
from cugro_ros.core.cugro.evaluation import evaluate_checkpoint
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.data import write_dataset
from cugro_ros.core.evaluation import continual_metrics, normalized_score, run_episodes
from cugro_ros.core.evaluation.report import format_table, method_result, plot_results, results_document
from cugro_ros.core.tasks import make_env, reference_tasks
from cugro_ros.runs.method_evaluation import MethodEvaluator
from cugro_ros.runs.trainer import ContinualTrainer

torch.set_num_threads(1)


def test_metrics_by_hand():
    s = [[0.8, None, None],
         [0.6, 0.9, None],
         [0.5, 0.7, 1.0]]
    m = continual_metrics(s)
    assert m["final"] == [0.5, 0.7, 1.0]
    assert m["final_average"] == pytest.approx((0.5 + 0.7 + 1.0) / 3)
    # forgetting_j = max over earlier rows i in [j, K-1) of S[i][j] - S[K-1][j]
    assert m["forgetting"][0] == pytest.approx(0.8 - 0.5)
    assert m["forgetting"][1] == pytest.approx(0.9 - 0.7)
    assert m["forgetting"][2] is None
    assert m["mean_forgetting"] == pytest.approx((0.3 + 0.2) / 2)
    # BWT = mean_{j<K-1} S[K-1][j] - S[j][j]
    assert m["backward_transfer"] == pytest.approx(((0.5 - 0.8) + (0.7 - 0.9)) / 2)
    # learned average = mean_j S[j][j]; with BWT: final average = learned + BWT x (K-1)/K
    assert m["learned_average"] == pytest.approx((0.8 + 0.9 + 1.0) / 3)
    assert m["final_average"] == pytest.approx(m["learned_average"] + m["backward_transfer"] * 2 / 3)
    only_final = continual_metrics([[None, None], [0.4, 0.6]])       # multitask: the last row only
    assert only_final["final_average"] == pytest.approx(0.5)
    assert only_final["mean_forgetting"] is None and only_final["backward_transfer"] is None
    assert only_final["learned_average"] is None
    with pytest.raises(ValueError, match="square"):
        continual_metrics([[1.0, 2.0]])


def test_normalized_score():
    assert normalized_score(-50.0, -100.0, 0.0) == pytest.approx(0.5)
    assert normalized_score(-100.0, -100.0, 0.0) == 0.0 and normalized_score(0.0, -100.0, 0.0) == 1.0
    assert normalized_score(1.0, float("nan"), 0.0) is None and normalized_score(1.0, 2.0, 2.0) is None


class ConstantPolicy:
    """act_batch of zeros; records the batch sizes it was asked for."""

    def __init__(self, act_dim):
        self.act_dim, self.batches = act_dim, []

    def act_batch(self, obs, task_index, deterministic=False):
        self.batches.append(len(obs))
        return np.zeros((len(obs), self.act_dim))


def test_run_episodes_steps_all_envs_together():
    spec = reference_tasks("hopper_vel", 1, horizon=30)[0]     # hopper: episodes can end early
    policy = ConstantPolicy(3)
    returns = run_episodes(policy, spec, 0, episodes=3, seed=5)
    assert max(policy.batches) == 3 and len(policy.batches) <= 30
    assert policy.batches == sorted(policy.batches, reverse=True)   # finished envs leave the batch
    for e, ret in enumerate(returns):                                # same as one env stepped alone
        env = make_env(spec)
        env.reset(seed=5 + e)
        total, done = 0.0, False
        while not done:
            _, r, term, trunc, _ = env.step(np.zeros(3))
            total, done = total + r, term or trunc
        env.close()
        assert ret == pytest.approx(total)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval")
    datasets = [scripted_dataset(s, 300, seed=i) for i, s in enumerate(reference_tasks("halfcheetah_vel", 2, 40))]
    config = load_config("test")
    evaluator = MethodEvaluator("finetune", out, 2, config, datasets=datasets)
    paths = ContinualTrainer(config, "finetune", out).run(datasets, on_task=evaluator.on_task)
    return out, paths, evaluator, datasets


def test_evaluate_checkpoint_rows_and_matrix(run):
    out, paths, evaluator, datasets = run
    first, last = evaluator.rows[0], evaluator.rows[1]
    assert first["tasks"] == [0] and last["tasks"] == [0, 1]
    assert all(len(r) == 2 for r in last["episode_returns"])              # test profile: 2 episodes per task
    again = evaluate_checkpoint(paths[-1])
    assert again["returns"] == last["returns"]                             # fixed seeds, seeded acting
    for k in (0, 1):
        d = datasets[k]
        assert last["scores"][k] == pytest.approx((last["returns"][k] - d.random_return)
                                                  / (d.behavior_return - d.random_return))
    entry = evaluator.finish(paths)
    assert (out / "results.json").is_file() and (out / "evaluations.json").is_file()
    assert np.array(entry["returns"], dtype=float).shape == (2, 2) and entry["returns"][0][1] is None
    assert entry["scores"][1] == last["scores"] and entry["final_scores"] == last["scores"]
    assert entry["forgetting"][0] == pytest.approx(first["scores"][0] - last["scores"][0])
    assert entry["backward_transfer"] == pytest.approx(last["scores"][0] - first["scores"][0])
    assert set(entry["wall_time"]["per_task"][1]["phases"]) == {"replay", "state", "behavior", "relabel", "critic"}


def test_report_json_plots_and_table(run, tmp_path):
    out, paths, evaluator, datasets = run
    entry = method_result("finetune", 2, evaluator.rows)
    multitask = method_result("multitask", 2, {1: evaluator.rows[1]})
    doc = results_document({"finetune": entry, "multitask": multitask}, [d.spec.to_dict() for d in datasets], [],
                           load_config("test").to_dict(), 2, 1000)
    text = json.dumps(doc, allow_nan=False)                                 # strict JSON: no NaN
    assert json.loads(text)["methods"]["multitask"]["returns"][0] == [None, None]
    files = plot_results(doc, tmp_path)
    assert sorted(p.name for p in files) == ["final_scores.png", "scores_finetune.png", "scores_multitask.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in files)
    table = format_table(doc)
    assert "finetune" in table and "multitask" in table and "task1" in table


def test_cli_train_and_evaluate(tmp_path, capsys):
    specs = reference_tasks("halfcheetah_vel", 2, 40)
    files = []
    for i, s in enumerate(specs):
        files.append(str(write_dataset(tmp_path / f"task{i}.mcap", scripted_dataset(s, 200, seed=i))))
    out = tmp_path / "run"
    assert cugro_main(["train", "--config", "test", "--method", "noise", "--out", str(out), "--quiet",
                       "--set", "critic.steps=20", *files]) == 0
    assert (out / "task_01" / "manifest.json").is_file()
    capsys.readouterr()
    assert cugro_main(["evaluate", str(out), "--episodes", "1", "--json", str(tmp_path / "ev.json")]) == 0
    printed = capsys.readouterr().out
    assert "task_01" in printed and "halfcheetah_vel" in printed
    assert json.loads((tmp_path / "ev.json").read_text())["tasks"] == [0, 1]
    # the behaviour model alone: one candidate, no critic
    assert cugro_main(["evaluate", str(out), "--episodes", "1", "--candidates", "1", "--num-selected", "1",
                       "--alpha", "0", "--json", str(tmp_path / "bc.json")]) == 0
    acting = json.loads((tmp_path / "bc.json").read_text())["acting"]
    assert (acting["num_candidates"], acting["num_selected"], acting["alpha"]) == (1, 1, 0.0)
    capsys.readouterr()
    assert cugro_main(["evaluate", str(out), "--episodes", "1", "--candidates", "1"]) == 2
    assert "acting.num_selected" in capsys.readouterr().err
    for flag, value in (("--seed", "-5"), ("--episodes", "0")):   # -5 was gymnasium's traceback at the first reset
        with pytest.raises(SystemExit) as stop:
            cugro_main(["evaluate", str(out), flag, value])
        assert stop.value.code == 2 and f"argument {flag}: {value} is not >= " in capsys.readouterr().err
    from cugro_ros.core.cugro.evaluation import evaluate_checkpoint

    with pytest.raises(ValueError, match="seed >= 0"):
        evaluate_checkpoint(out / "task_01", 1, -5)
    assert cugro_main(["train", "--config", "test", "--set", "critic.stepz=1", "--out", str(out), *files]) == 2
    assert "unknown key 'critic.stepz'" in capsys.readouterr().err
    assert cugro_main(["evaluate", str(tmp_path)]) == 2
    assert "holds no complete checkpoint" in capsys.readouterr().err


def test_a_run_writes_its_losses_and_scores_as_tensorboard_scalars(tmp_path, capsys):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    specs = reference_tasks("halfcheetah_vel", 2, 40)
    files = [str(write_dataset(tmp_path / f"task{i}.mcap", scripted_dataset(s, 200, seed=i)))
             for i, s in enumerate(specs)]
    out = tmp_path / "run"
    assert cugro_main(["train", "--config", "test", "--method", "cugro", "--out", str(out), "--quiet", "--evaluate",
                       "--set", "critic.steps=20", "--set", "evaluation.episodes=1", *files]) == 0
    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for task in ("task_00", "task_01"):
        assert {f"{task}/behavior_model/loss", f"{task}/critic/loss"} <= tags, tags
    assert "task_01/state_model/loss" in tags or "task_00/state_model/loss" in tags
    scores = events.Scalars("eval/task_00/score")
    assert [e.step for e in scores] == [0, 1] and all(np.isfinite(e.value) for e in scores)   # a score-matrix row each
    assert [e.step for e in events.Scalars("eval/task_01/score")] == [1]
    losses = events.Scalars("task_00/critic/loss")
    assert losses and losses[-1].step == 20
    assert (out / "losses.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    off = tmp_path / "off"
    assert cugro_main(["train", "--config", "test", "--method", "finetune", "--out", str(off), "--quiet",
                       "--no-tensorboard", "--set", "critic.steps=5", files[0]]) == 0
    assert not (off / "tensorboard").exists()


def test_stored_evaluation_settings_from_before_a_new_acting_field_still_match():
    """evaluations.json written before `acting.candidates` existed is reused (its default is what was used);
    a real difference (another seed) or an unreadable key is not."""
    import json

    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.runs.method_evaluation import _settings_key

    c = load_config("test").to_dict()
    old = {"evaluation": c["evaluation"], "acting": {k: v for k, v in c["acting"].items() if k != "candidates"}}
    now = _settings_key({"evaluation": c["evaluation"], "acting": c["acting"]})
    assert _settings_key(json.dumps(old, sort_keys=True)) == now
    assert _settings_key({**old, "evaluation": {**c["evaluation"], "seed": 7}}) != now
    assert _settings_key("{not json") is None and _settings_key({"acting": {"nope": 1}}) is None


def test_a_copied_run_reuses_its_evaluations_and_a_changed_checkpoint_is_evaluated_again(run, tmp_path, monkeypatch):
    """Rows are tied to the checkpoint's manifest digest, not only its path: a run directory copied elsewhere
    (another machine, a second benchmark) is not evaluated again; a manifest that changed under the same
    path is."""
    import shutil

    import cugro_ros.runs.method_evaluation as me

    out, paths, evaluator, datasets = run
    evaluator.finish(paths)
    copy = tmp_path / "copied"
    shutil.copytree(out, copy)
    calls = []
    real = me.evaluate_checkpoint
    monkeypatch.setattr(me, "evaluate_checkpoint", lambda path, *a, **k: calls.append(path) or real(path, *a, **k))
    moved = MethodEvaluator("finetune", copy, 2, load_config("test"), datasets=datasets)
    copied_paths = [copy / p.name for p in paths]
    entry = moved.finish(copied_paths)
    assert calls == [] and entry["final_scores"] == evaluator.rows[1]["scores"]
    stored = json.loads((copy / "evaluations.json").read_text())["rows"]
    assert stored["1"]["checkpoint"] == str(copied_paths[1])                 # the row now names where it lies
    manifest = copied_paths[1] / "manifest.json"
    manifest.write_text(manifest.read_text().replace('"finetune"', '"finetune" ', 1))   # another manifest
    again = MethodEvaluator("finetune", copy, 2, load_config("test"), datasets=datasets)
    again.finish(copied_paths)
    assert calls == [copied_paths[1]]                                         # only the changed one
