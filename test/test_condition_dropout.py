"""`behavior.condition_dropout` (ours): the task one-hot of a random fraction of the behaviour model's training rows
is zeroed, so mu(a | s, k) also learns mu(a | s) over the union; acting and replay keep the one-hot."""

from __future__ import annotations

import pytest
import torch

from cugro_ros.core.cugro.config import ConfigError, load_config
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.diffusion.models import BehaviorModel
from cugro_ros.core.diffusion.schedule import VPSchedule
from cugro_ros.core.tasks import reference_tasks

NET = {"widths": [16, 8], "embed_dim": 8, "fourier_features": 4}


def _batch(n=12, slots=4):
    torch.manual_seed(0)
    return torch.rand(n, 3) * 2 - 1, torch.rand(n, 2) * 2 - 1, torch.randint(0, slots, (n,))


def _gen():
    return torch.Generator().manual_seed(7)


def test_off_is_the_plain_loss_and_an_unconditioned_model_ignores_it():
    s, a, k = _batch()
    conditioned = BehaviorModel(3, 2, NET, VPSchedule(), num_task_slots=4)
    plain = conditioned.loss(s, a, k, generator=_gen())
    assert torch.equal(conditioned.loss(s, a, k, generator=_gen(), condition_dropout=0.0), plain)
    assert not torch.allclose(conditioned.loss(s, a, k, generator=_gen(), condition_dropout=0.5), plain)
    paper = BehaviorModel(3, 2, NET, VPSchedule())       # mu(a | s): nothing to drop
    assert torch.equal(paper.loss(s, a, generator=_gen(), condition_dropout=0.5), paper.loss(s, a, generator=_gen()))


def test_it_zeroes_the_one_hot_of_about_that_fraction_of_rows_and_nothing_else(monkeypatch):
    s, a, k = _batch(4000)
    model = BehaviorModel(3, 2, NET, VPSchedule(), num_task_slots=4)
    seen = []
    forward = model.net.forward
    monkeypatch.setattr(model.net, "forward", lambda x, t, cond: seen.append(cond) or forward(x, t, cond))
    model.loss(s, a, k, generator=_gen(), condition_dropout=0.3)
    (cond,) = seen
    assert torch.equal(cond[:, :3], s)                                   # the states are never touched
    one_hot = cond[:, 3:]
    dropped = one_hot.sum(dim=1) == 0
    assert 0.27 < dropped.float().mean().item() < 0.33
    kept = ~dropped
    assert torch.equal(one_hot[kept].argmax(dim=1), k[kept])             # the others keep their own task


def test_shards_drop_the_rows_one_process_would():
    s, a, k = _batch()
    model = BehaviorModel(3, 2, NET, VPSchedule(), num_task_slots=4)
    full = model.loss(s, a, k, generator=_gen(), condition_dropout=0.4)
    parts = [model.loss(s[r * 4:(r + 1) * 4], a[r * 4:(r + 1) * 4], k[r * 4:(r + 1) * 4], generator=_gen(),
                        shard=(r, 3), condition_dropout=0.4) for r in range(3)]
    assert torch.allclose(torch.stack(parts).mean(), full, rtol=1e-6)


def test_the_learner_trains_with_it_and_the_config_refuses_bad_values():
    data = scripted_dataset(reference_tasks("halfcheetah_vel", 1)[0], 300, seed=0)
    weights = []
    for p in (0.0, 0.5):
        learner = CuGROLearner(load_config("test", {"behavior.task_conditioned": True,
                                                    "behavior.condition_dropout": p}), "cugro")
        learner.learn_task(data)
        weights.append(torch.cat([w.detach().flatten() for w in learner.behavior.parameters()]))
    assert not torch.equal(*weights)
    with pytest.raises(ConfigError, match="behavior.condition_dropout"):
        load_config("test", {"behavior.condition_dropout": 1.0})
    with pytest.raises(ConfigError, match="state.condition_dropout"):
        load_config("test", {"state.condition_dropout": 0.2})
