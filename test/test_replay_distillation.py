"""`behavior.distill` / `state.distill` (ours): replayed rows regress the frozen previous model's noise
prediction instead of the noise drawn for them (cugro_ros/core/cugro/teacher.py)."""

import copy
import math

import numpy as np
import pytest
import torch
from torch import nn

from cugro_ros.core.cugro.config import load_config
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.cugro.teacher import TeacherTargets, frame_map, frozen_copy
from cugro_ros.core.diffusion.models import BehaviorModel
from cugro_ros.core.normalize import MinMaxNormalizer
from cugro_ros.core.tasks import reference_tasks

NET = {"widths": [32, 16], "embed_dim": 16, "fourier_features": 8}


class _Affine(nn.Module):
    """eps(x, t, c) = 0.5 x + t + c[:, :1]: a known noise predictor."""

    def forward(self, x, t, c):
        return 0.5 * x + t[:, None] + c[:, :1]


def test_the_frame_map_is_the_affine_map_between_two_normalisations():
    rng = np.random.default_rng(0)
    new = MinMaxNormalizer().fit(rng.normal(size=(50, 3)) * 2.0)
    old = MinMaxNormalizer().fit(rng.normal(size=(50, 3)) + 0.3)
    s, b = frame_map(new, old, 3)
    x = rng.uniform(-1.5, 1.5, size=(20, 3))
    np.testing.assert_allclose(old.normalize(new.denormalize(x)), s * x + b, atol=1e-12)
    s, b = frame_map(new, new, 3)
    np.testing.assert_allclose(s, 1.0, atol=1e-12)
    np.testing.assert_allclose(b, 0.0, atol=1e-12)


def test_replayed_rows_get_the_old_prediction_through_the_frame_map_and_real_rows_keep_z():
    n, d = 6, 2
    pseudo = torch.tensor([True, False, True, False, True, True])
    cond = torch.arange(n * 3, dtype=torch.float32).reshape(n, 3)
    scale = torch.full((n, d), 2.0)
    offset = torch.full((n, d), 0.5)
    teacher = TeacherTargets(_Affine(), pseudo, cond, scale, offset)
    assert teacher.rows == 4
    idx = torch.tensor([5, 1, 0, 3])                        # a batch: rows 5, 1, 0, 3 in that order
    x_t, t = torch.randn(4, d), torch.rand(4)
    alpha, z = torch.rand(4, 1), torch.randn(4, d)
    y = teacher.for_rows(idx)(x_t, t, alpha, z)
    for i, row in enumerate(idx.tolist()):
        if pseudo[row]:   # eps_old(s x_t + alpha b, t, c') / s
            x_old = 2.0 * x_t[i] + alpha[i] * 0.5
            expected = (0.5 * x_old + t[i] + cond[row, 0]) / 2.0
            torch.testing.assert_close(y[i], expected)
        else:
            torch.testing.assert_close(y[i], z[i])
    with pytest.raises(ValueError, match="cond has 5 rows"):
        TeacherTargets(_Affine(), pseudo, cond[:5], scale, offset)


def test_a_student_equal_to_its_teacher_has_no_loss_on_replayed_rows():
    torch.manual_seed(0)
    model = BehaviorModel(3, 2, NET)
    teacher_net = frozen_copy(model.net)
    states, actions = torch.rand(64, 3) * 2 - 1, torch.rand(64, 2) * 2 - 1
    ones, zeros = torch.ones(64, 2), torch.zeros(64, 2)
    every = TeacherTargets(teacher_net, torch.ones(64, dtype=torch.bool), model.condition(states, None), ones, zeros)
    idx = torch.arange(64)
    loss = model.loss(states, actions, generator=torch.Generator().manual_seed(1), target=every.for_rows(idx))
    assert float(loss.detach()) < 1e-10
    none = TeacherTargets(teacher_net, torch.zeros(64, dtype=torch.bool), model.condition(states, None), ones, zeros)
    plain = model.loss(states, actions, generator=torch.Generator().manual_seed(1))
    same = model.loss(states, actions, generator=torch.Generator().manual_seed(1), target=none.for_rows(idx))
    assert float(plain.detach()) > 0.1 and torch.equal(plain, same)
    assert not any(p.requires_grad for p in teacher_net.parameters())


def test_distilling_keeps_a_model_closer_to_its_teacher_than_training_on_its_samples():
    """The mechanism it is for: a model trained on a new task's rows beside pseudo pairs drawn from its
    predecessor drifts from the predecessor on the old states; with the predecessor's own predictions as
    the pseudo rows' targets it drifts less (same steps, same rows, same noise)."""
    torch.manual_seed(0)
    teacher = BehaviorModel(2, 2, NET)
    old_states = torch.rand(512, 2) - 1.0                  # the old task's states in [-1, 0]^2
    new_states = torch.rand(512, 2)                        # the new task's in [0, 1]^2
    opt = torch.optim.Adam(teacher.parameters(), 3e-3)
    for _ in range(300):   # a teacher that knows a = 0.5 s + (0.6, -0.4) on the old states
        idx = torch.randint(0, 512, (128,))
        a = 0.5 * old_states[idx] + torch.tensor([[0.6, -0.4]]) + 0.05 * torch.randn(128, 2)
        opt.zero_grad()
        teacher.loss(old_states[idx], a).backward()
        opt.step()
    with torch.no_grad():
        pseudo_actions = teacher.sample(old_states, steps=10, generator=torch.Generator().manual_seed(2))
    states = torch.cat([old_states, new_states])
    actions = torch.cat([pseudo_actions, -0.5 * new_states])
    is_pseudo = torch.arange(1024) < 512
    frozen = frozen_copy(teacher.net)
    probe_x, probe_t = torch.rand(256, 2) * 2 - 1, torch.rand(256) * 0.9 + 0.05
    probe_c = teacher.condition(torch.rand(256, 2) - 1.0, None)   # old states

    def drift(distill: bool) -> float:
        student = copy.deepcopy(teacher)
        opt = torch.optim.Adam(student.parameters(), 3e-3)
        targets = TeacherTargets(frozen, is_pseudo, teacher.condition(states, None), torch.ones(1024, 2),
                                 torch.zeros(1024, 2))
        gen, pick = torch.Generator().manual_seed(3), torch.Generator().manual_seed(4)
        for _ in range(200):
            idx = torch.randint(0, 1024, (128,), generator=pick)
            extra = {"target": targets.for_rows(idx)} if distill else {}
            opt.zero_grad()
            student.loss(states[idx], actions[idx], generator=gen, **extra).backward()
            opt.step()
        with torch.no_grad():
            return float((student.net(probe_x, probe_t, probe_c) - frozen(probe_x, probe_t, probe_c)).pow(2).mean())

    on_samples, distilled = drift(False), drift(True)
    assert distilled < 0.5 * on_samples, (distilled, on_samples)


@pytest.fixture(scope="module")
def datasets():
    specs = reference_tasks("halfcheetah_vel", 2)
    return [scripted_dataset(s, 400, seed=i) for i, s in enumerate(specs)]


def _learn(datasets, n, overrides=None):
    learner = CuGROLearner(load_config("test", overrides), "cugro")
    for i in range(n):
        learner.learn_task(datasets[i], old_datasets=datasets[:i])
    return learner


def test_distill_is_a_setting_that_acts_on_the_replayed_rows_only(datasets):
    on = {"behavior.distill": True, "state.distill": True}
    first_plain, first_on = _learn(datasets, 1), _learn(datasets, 1, on)
    for a, b in ((first_plain.behavior, first_on.behavior), (first_plain.state_model, first_on.state_model)):
        assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters(), strict=True))  # no replay yet
    plain, distilled = _learn(datasets, 2), _learn(datasets, 2, on)
    phases = distilled.history[1]["phases"]
    assert phases["behavior"]["distilled_rows"] == phases["behavior"]["rows"] - phases["behavior"]["real_rows"] > 0
    assert phases["state"]["distilled_rows"] == phases["state"]["rows"] - len(datasets[1]) > 0
    assert plain.history[1]["phases"]["behavior"]["distilled_rows"] == 0
    assert any(not torch.equal(p, q) for p, q in zip(plain.behavior.parameters(), distilled.behavior.parameters(),
                                                     strict=True))


def test_newest_first_fits_the_new_tasks_real_rows_alone_after_the_teacher_is_taken(datasets, monkeypatch):
    """`behavior.newest_first_epochs` (ours): a first fit on the new task's real rows only, then the union;
    the teacher of the replayed rows is the model as it was before either fit. No replay, no first fit."""
    on = {"behavior.distill": True, "behavior.newest_first_epochs": 2.0}
    learner = CuGROLearner(load_config("test", on), "cugro")
    learner.learn_task(datasets[0])
    assert "newest_first_fit" not in learner.history[0]["phases"]["behavior"]      # task 0: nothing replayed
    events = []
    fit_model, take_teacher = learner._fit_model, learner._behavior_teacher

    def weights():
        return torch.cat([p.detach().flatten() for p in learner.behavior.parameters()]).clone()

    def spy_fit(model, c, phase, label, data, position, **kw):
        if model is learner.behavior:
            events.append((kw.get("stage", ""), len(data[0]), weights(), kw.get("teacher")))
        return fit_model(model, c, phase, label, data, position, **kw)

    def spy_teacher(*args):
        teacher = take_teacher(*args)
        events.append(("teacher", 0, torch.cat([p.flatten() for p in teacher.net.parameters()]), None))
        return teacher

    monkeypatch.setattr(learner, "_fit_model", spy_fit)
    monkeypatch.setattr(learner, "_behavior_teacher", spy_teacher)
    learner.learn_task(datasets[1])
    assert [e[0] for e in events] == ["teacher", "newest", ""]
    (_, _, taught, _), (_, newest_rows, before, newest_teacher), (_, union_rows, after_first, union_teacher) = events
    assert newest_rows == len(datasets[1]) and union_rows > newest_rows        # real rows only, then the union
    assert newest_teacher is None and union_teacher is not None
    assert torch.equal(taught, before) and not torch.equal(before, after_first)   # the pre-task model teaches
    stats = learner.history[1]["phases"]["behavior"]
    batch = learner.config.behavior.batch_size
    assert stats["newest_first_fit"]["steps"] == math.ceil(2.0 * len(datasets[1]) / batch)   # 2 passes
