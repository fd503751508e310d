"""`acting.shared_candidates` (ours): some of the M candidates come from the shared mu(a | s) that a behaviour
model trained with condition dropout has (its task one-hot zeroed); the task's critic head chooses among all."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cugro_ros.core.acting import select_actions
from cugro_ros.core.cugro.config import ConfigError, load_config
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.diffusion.models import BehaviorModel
from cugro_ros.core.diffusion.schedule import VPSchedule
from cugro_ros.core.tasks import reference_tasks

NET = {"widths": [16, 8], "embed_dim": 8, "fourier_features": 4}


def _gen():
    return torch.Generator().manual_seed(3)


def _model():
    torch.manual_seed(0)
    return BehaviorModel(3, 2, NET, VPSchedule(), num_task_slots=4)


def _draw(model, task, shared, m=4):
    s = torch.linspace(-1, 1, 6).view(2, 3)
    return model.sample(s, steps=4, generator=_gen(), num_per_state=m, task_ids=task,
                        shared_per_state=shared).view(2, m, -1)


def test_the_last_candidates_of_each_state_are_the_shared_models_and_the_first_the_tasks():
    model = _model()
    conditioned, shared, half = _draw(model, 1, 0), _draw(model, 1, 4), _draw(model, 1, 2)
    assert torch.equal(shared, _draw(model, 2, 4))              # no task in the condition: the task is moot
    assert not torch.allclose(conditioned, shared)
    assert torch.allclose(half[:, :2], conditioned[:, :2], atol=1e-6)   # same noise, the task's condition
    assert torch.allclose(half[:, 2:], shared[:, 2:], atol=1e-6)        # same noise, the one-hot zeroed


def test_sampling_refuses_what_has_no_shared_branch_or_too_many():
    with pytest.raises(ValueError, match="shared_per_state must be in"):
        _draw(_model(), 1, 5)
    paper = BehaviorModel(3, 2, NET, VPSchedule())
    with pytest.raises(ValueError, match="task-conditioned"):
        paper.sample(torch.zeros(1, 3), steps=2, num_per_state=2, shared_per_state=1)


def test_the_critic_head_chooses_among_all_candidates():
    model = _model()
    s = torch.zeros(1, 3)
    cand = model.sample(s, steps=4, generator=_gen(), num_per_state=8, task_ids=0, shared_per_state=4)
    unique = [i for i in range(8) if sum(torch.equal(cand[i], other) for other in cand) == 1]
    picks = [min(i for i in unique if i < 4), min(i for i in unique if i >= 4)]   # one of mu(a | s, k)'s, one shared
    for pick in picks:
        target = cand[pick]
        a = select_actions(model, lambda st, ac, t=target: -(ac - t).abs().sum(dim=1), s, num_candidates=8,
                           deterministic=True, steps=4, generator=_gen(), task_ids=0, shared_candidates=4)
        assert torch.equal(a[0], cand[pick])


def test_the_config_refuses_it_without_condition_dropout_and_the_learner_acts_with_it():
    with pytest.raises(ConfigError, match="acting.shared_candidates"):
        load_config("test", {"behavior.task_conditioned": True, "acting.shared_candidates": 4})
    with pytest.raises(ConfigError, match="acting.shared_candidates"):
        load_config("test", {"behavior.task_conditioned": True, "behavior.condition_dropout": 0.2,
                             "acting.num_candidates": 8, "acting.num_selected": 2, "acting.shared_candidates": 9})
    config = load_config("test", {"behavior.task_conditioned": True, "behavior.condition_dropout": 0.2})
    learner = CuGROLearner(config, "cugro")
    data = scripted_dataset(reference_tasks("halfcheetah_vel", 1)[0], 300, seed=0)
    learner.learn_task(data)
    obs = data.obs[:5]
    plain = learner.act_batch(obs, 0, generator=torch.Generator().manual_seed(1))
    m = config.acting.num_candidates
    learner.config = config.replace(**{"acting.shared_candidates": m})
    mixed = learner.act_batch(obs, 0, generator=torch.Generator().manual_seed(1))
    assert mixed.shape == plain.shape and np.all(np.isfinite(mixed))
    assert not np.allclose(mixed, plain)


def test_cugro_evaluate_takes_it_for_a_checkpoint_with_a_shared_model_and_refuses_it_for_one_without(
        tmp_path, capsys):
    import json

    from cugro_ros.cli import main as cugro_main
    from cugro_ros.core.data import write_dataset

    spec = reference_tasks("halfcheetah_vel", 1, 40)[0]
    data = str(write_dataset(tmp_path / "task0.mcap", scripted_dataset(spec, 200, seed=0)))
    for name, dropout in (("shared", "0.2"), ("plain", "0")):
        assert cugro_main(["train", "--config", "test", "--method", "cugro", "--out", str(tmp_path / name), "--quiet",
                           "--no-tensorboard", "--set", "critic.steps=5", "--set", "behavior.task_conditioned=true",
                           "--set", f"behavior.condition_dropout={dropout}", data]) == 0
    # the run's own evaluation (train --evaluate, a benchmark's) acts with the config's setting
    assert cugro_main(["train", "--config", "test", "--method", "cugro", "--out", str(tmp_path / "evaluated"),
                       "--quiet", "--no-tensorboard", "--evaluate", "--set", "critic.steps=5", "--set",
                       "evaluation.episodes=1", "--set", "behavior.task_conditioned=true", "--set",
                       "behavior.condition_dropout=0.2", "--set", "acting.shared_candidates=3", data]) == 0
    rows = json.loads((tmp_path / "evaluated" / "evaluations.json").read_text())["rows"]
    assert rows["0"]["acting"]["shared_candidates"] == 3
    capsys.readouterr()
    assert cugro_main(["evaluate", str(tmp_path / "shared"), "--episodes", "1", "--shared-candidates", "2",
                       "--json", str(tmp_path / "ev.json")]) == 0
    assert json.loads((tmp_path / "ev.json").read_text())["acting"]["shared_candidates"] == 2
    assert cugro_main(["evaluate", str(tmp_path / "plain"), "--episodes", "1", "--shared-candidates", "2"]) == 2
    assert "needs a behaviour model with a shared mu(a | s)" in capsys.readouterr().err
