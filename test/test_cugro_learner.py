"""Algorithm 1 at the `test` profile: pseudo samples, distillation, the methods, determinism."""

import numpy as np
import pytest
import torch

from cugro_ros.core.cugro.config import load_config
from cugro_ros.core.cugro.learner import CuGROLearner, LearnerError
from cugro_ros.core.cugro.methods import METHODS
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.tasks import reference_tasks

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def datasets():
    specs = reference_tasks("halfcheetah_vel", 3)
    return [scripted_dataset(s, 400, seed=i) for i, s in enumerate(specs)]


def _run(method, datasets, n=2, overrides=None, hook=None):
    learner = CuGROLearner(load_config("test", overrides), method)
    if method == "multitask":
        learner.learn_joint(datasets[:n], on_phase=hook)
    else:
        for i in range(n):
            learner.learn_task(datasets[i], old_datasets=datasets[:i], on_phase=hook)
    return learner


def _capture_replay(store):
    def hook(learner, progress):
        if progress.replay:
            store[(progress.position, progress.phases_done[-1])] = {k: v.copy() for k, v in progress.replay.items()}
    return hook


def test_pseudo_sample_counts_and_conditions(datasets):
    config = load_config("test")
    learner = CuGROLearner(config, "cugro")
    calls = []
    replay = {}
    learner.learn_task(datasets[0])
    learner.learn_task(datasets[1])
    original = learner.state_model.sample

    def spy(task_id, n, **kw):
        calls.append((int(task_id), int(n)))
        return original(task_id, n, **kw)

    learner.state_model.sample = spy
    learner.learn_task(datasets[2], on_phase=_capture_replay(replay))
    n = round(config.replay.pseudo_ratio * len(datasets[2]))
    # p(s | k) is asked for old tasks 0 and 1 only, N = pseudo_ratio * |D_K| each (in generation batches)
    assert sorted({k for k, _ in calls}) == [0, 1]
    assert {k: sum(c for kk, c in calls if kk == k) for k in (0, 1)} == {0: n, 1: n}
    r = replay[(2, "replay")]
    assert r["states"].shape == (2 * n, datasets[2].obs_dim) and r["actions"].shape == (2 * n, datasets[2].act_dim)
    assert np.bincount(r["heads"]).tolist() == [n, n]
    # pseudo states lie in their task's box; pseudo actions in the data's action box
    for k in (0, 1):
        rows = r["heads"] == k
        box = learner.records[k].state_norm
        assert np.all(r["states"][rows] >= box.low - 1e-6) and np.all(r["states"][rows] <= box.high + 1e-6)
    assert np.all(np.abs(r["actions"]) <= 1.0 + 1e-6)
    # labels are the frozen critic's heads 0/1 on the pseudo pairs
    assert "labels" in r and r["labels"].shape == (2 * n,)
    stats = learner.history[-1]["phases"]
    assert stats["replay"]["pseudo_samples"] == 2 * n and stats["replay"]["pseudo_per_s"] > 0
    assert stats["critic"]["distilled_heads"] == [0, 1]
    assert stats["state"]["rows"] == len(datasets[2]) + 2 * n      # real + pseudo, uniform over the union


def _head_mse(learner, replay, head):
    rows = replay["heads"] == head
    s, a = learner.frame.normalize(replay["states"][rows], replay["actions"][rows], replay["heads"][rows])
    with torch.no_grad():
        q = learner.critic(torch.as_tensor(s, dtype=torch.float32), torch.as_tensor(a, dtype=torch.float32), head)
    return float(np.mean((q.numpy() - replay["labels"][rows]) ** 2))


def test_old_heads_are_distilled_and_the_new_head_is_fitted(datasets):
    overrides = {"critic.steps": 400, "critic.lr": 3e-3}
    results = {}
    for lam in (1.0, 0.0):
        replay = {}
        learner = _run("cugro", datasets, 2, {**overrides, "critic.distill_lambda": lam}, _capture_replay(replay))
        pairs = replay[(1, "relabel")]                        # the pairs and Q_old^0 labels the critic saw
        results[lam] = _head_mse(learner, pairs, 0)
        # the new head fits task 1's normalised Monte-Carlo targets (unit variance; noisy returns of a
        # noisy policy, so not to zero)
        s, a = learner.frame.normalize(datasets[1].obs, datasets[1].actions, np.ones(len(datasets[1]), int))
        with torch.no_grad():
            q1 = learner.critic(torch.as_tensor(s, dtype=torch.float32), torch.as_tensor(a, dtype=torch.float32), 1)
        target = learner.mc_targets(datasets[1], 1)
        assert float(np.mean((q1.numpy() - target) ** 2)) < 0.6 * float(np.var(target))
    # with lambda = 1 head 0 stays close to the old critic on the pseudo pairs; with lambda = 0 it drifts
    assert results[1.0] < 0.02
    assert results[1.0] < results[0.0] / 3


def test_cugro_paper_is_cugro_with_the_papers_behavior_model_whatever_the_profile_says():
    from cugro_ros.core.cugro.config import load_config
    from cugro_ros.core.cugro.learner import CuGROLearner

    config = load_config("test", {"behavior.task_conditioned": True})
    paper, ours = METHODS["cugro_paper"], METHODS["cugro"]
    assert CuGROLearner(config, "cugro_paper").config.behavior.task_conditioned is False
    assert CuGROLearner(config, "cugro").config.behavior.task_conditioned is True
    assert paper.configure(paper.configure(config)) == paper.configure(config)     # idempotent
    assert ours.configure(config) is config
    assert (paper.state_source, paper.distill) == (ours.state_source, ours.distill)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_learns_a_two_task_sequence(datasets, method):
    replay = {}
    learner = _run(method, datasets, 2, hook=_capture_replay(replay))
    assert learner.num_tasks == 2 and learner.critic.num_heads == 2
    assert learner.act_batch(datasets[0].obs[:3], 0).shape == (3, datasets[0].act_dim)
    assert (learner.state_model is not None) == (method in ("cugro", "cugro_paper", "no_distill"))
    r = replay.get((1, "replay"))
    if method == "finetune":
        assert r is None                                                  # no replay at all
    elif method in ("oracle", "multitask"):
        np.testing.assert_array_equal(r["states"], datasets[0].obs)      # the real old data
        np.testing.assert_allclose(r["labels"], learner.mc_targets(datasets[0], 0))
    elif method == "noise":
        box = learner.records[0].state_norm
        z = box.normalize(r["states"])
        assert np.all(np.abs(z) <= 1 + 1e-9) and abs(float(z.mean())) < 0.1  # N(0,1) clipped, in task 0's box
    if method == "no_distill":
        assert "labels" not in r and learner.history[-1]["phases"]["critic"]["distilled_heads"] == []
    with pytest.raises(LearnerError, match="task index 2 has not been learned"):
        learner.act_batch(datasets[0].obs[:1], 2)


def test_oracle_needs_the_old_datasets(datasets):
    learner = CuGROLearner(load_config("test"), "oracle")
    learner.learn_task(datasets[0])
    with pytest.raises(LearnerError, match="pass the 1 old dataset"):
        learner.learn_task(datasets[1])
    with pytest.raises(LearnerError, match="not the dataset task 0 was learned from"):
        learner.learn_task(datasets[1], old_datasets=[datasets[2]])


def test_two_runs_give_identical_weights(datasets):
    a = _run("cugro", datasets, 2).weights()
    b = _run("cugro", datasets, 2).weights()
    assert a.keys() == b.keys() == {"behavior", "state", "critic"}
    for name in a:
        for key in a[name]:
            assert torch.equal(a[name][key], b[name][key]), f"{name}.{key} differs between two seeded runs"
    c = CuGROLearner(load_config("test", {"seed": 1}), "cugro")
    c.learn_task(datasets[0])
    assert not torch.equal(c.weights()["critic"]["heads.0.weight"], a["critic"]["heads.0.weight"])


def test_global_frame_grows_and_task_frame_keeps_per_task_boxes(datasets):
    learner = _run("finetune", datasets, 2)
    g = learner.frame.global_state
    for r in learner.records:
        assert np.all(g.low <= r.state_norm.low) and np.all(g.high >= r.state_norm.high)
    t = _run("finetune", datasets, 2, {"normalization.policy_frame": "task"})
    assert t.frame.state_norm(1) is t.records[1].state_norm


def test_value_iterations_retarget_and_refit(datasets):
    learner = _run("cugro", datasets, 1, {"critic.value_iterations": 2, "critic.steps": 20})
    fit = learner.history[0]["phases"]["critic"]["critic_fit"]
    assert fit["steps"] == 40                                    # fitted twice
    planned = learner._planned_targets(datasets[0], 0, 2)
    mc = learner.mc_targets(datasets[0], 0)
    assert planned.shape == mc.shape and np.all(planned >= mc - 1e-9)   # max(R, V) never lowers a target
    assert np.any(planned > mc + 1e-6)


@pytest.mark.parametrize("method", ["cugro", "finetune"])
def test_warm_steps_apply_to_every_task_after_the_first(datasets, method):
    """`critic.warm_steps` (ours): the critic of task K > 0 starts from task K-1's and takes that many steps;
    task 0 keeps `critic.steps`."""
    learner = _run(method, datasets, 3, {"critic.steps": 30, "critic.warm_steps": 7})
    assert [h["phases"]["critic"]["critic_fit"]["steps"] for h in learner.history] == [30, 7, 7]
    assert [h["phases"]["critic"]["critic_fit"]["steps"]
            for h in _run(method, datasets, 2, {"critic.steps": 30}).history] == [30, 30]   # null: the paper


def test_warm_steps_leave_multitask_alone(datasets):
    """Multitask starts afresh at its one stage (position > 0): it keeps `critic.steps`."""
    joint = _run("multitask", datasets, 2, {"critic.steps": 30, "critic.warm_steps": 7})
    assert joint.history[-1]["phases"]["critic"]["critic_fit"]["steps"] == 30


def test_warm_steps_must_not_be_negative():
    from cugro_ros.core.cugro.config import ConfigError

    with pytest.raises(ConfigError, match="critic.warm_steps"):
        load_config("test", {"critic.warm_steps": -1})


def test_device_setting_is_checked():
    from cugro_ros.core.cugro.config import ConfigError

    with pytest.raises(ConfigError, match="'device' must be 'cpu' or 'cuda"):
        load_config("test", {"device": "tpu"})
    if not torch.cuda.is_available():
        with pytest.raises(LearnerError, match="device 'cuda' but CUDA is not available"):
            CuGROLearner(load_config("test", {"device": "cuda"}), "cugro")


def test_task_conditioned_behavior_uses_each_rows_task(datasets, tmp_path):
    """behavior.task_conditioned: trained on [s, one_hot(k)] with k the row's task (real K, pseudo k), pseudo
    actions of old task k drawn with condition k, acting on task k conditioned on k; survives a checkpoint."""
    from cugro_ros.core.cugro.policy import CuGROPolicy
    from cugro_ros.core.diffusion.models import BehaviorModel

    learner = CuGROLearner(load_config("test", {"behavior.task_conditioned": True}), "cugro")
    learner.learn_task(datasets[0])
    assert learner.behavior.num_task_slots == learner.config.max_tasks
    seen = []
    original = BehaviorModel.condition

    def spy(self, states, task_ids):
        seen.append(torch.as_tensor(task_ids).reshape(-1).tolist())
        return original(self, states, task_ids)

    BehaviorModel.condition = spy
    try:
        learner.learn_task(datasets[1])
        sampled, trained = seen[0], {k for ids in seen[1:] for k in ids}
        assert sampled == [0]                       # pseudo actions of old task 0 ask mu(a | s, 0)
        assert trained == {0, 1}                    # batches mix real rows (task 1) and pseudo rows (task 0)
        seen.clear()
        learner.act_batch(datasets[1].obs[:3], 1, generator=torch.Generator().manual_seed(0))
        assert seen == [[1]]
    finally:
        BehaviorModel.condition = original
    from cugro_ros.core.cugro.checkpoint import write_checkpoint

    path = tmp_path / "ckpt"
    write_checkpoint(path, learner.manifest(), learner.weights(), None)
    policy = CuGROPolicy.from_checkpoint(path)
    assert policy.learner.behavior.num_task_slots == learner.config.max_tasks
    obs = datasets[0].obs[:4]
    a = learner.act_batch(obs, 0, deterministic=True, generator=torch.Generator().manual_seed(3))
    b = policy.learner.act_batch(obs, 0, deterministic=True, generator=torch.Generator().manual_seed(3))
    assert np.allclose(a, b)


def test_the_one_pass_model_recovers_the_quantiles_of_a_known_distribution():
    """OnePassBehavior (core/cugro/one_pass.py): fitted by the Huber quantile loss to actions a = s * 0.5 + U(-0.4,
    0.4) it returns G(s, tau) ~ 0.5 s + (0.8 tau - 0.4), the tau-quantile; its samples are a batch per state."""
    from cugro_ros.core.cugro.one_pass import OnePassBehavior

    torch.manual_seed(0)
    model = OnePassBehavior(1, 1, hidden=(64, 64), features=16, kappa=0.01)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(1)
    for _ in range(1500):
        s = torch.rand(256, 1, generator=g) * 2 - 1
        a = 0.5 * s + (torch.rand(256, 1, generator=g) * 0.8 - 0.4)
        loss = model.loss(s, a, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    s = torch.tensor([[-0.6], [0.0], [0.6]])
    for tau in (0.1, 0.5, 0.9):
        got = model.actor(s, torch.full((3, 1), tau)).squeeze(1)
        assert torch.allclose(got, 0.5 * s.squeeze(1) + 0.8 * tau - 0.4, atol=0.06), (tau, got)
    draws = model.sample(s, num_per_state=400, generator=g)
    assert draws.shape == (1200, 1)
    per_state = draws.reshape(3, 400, 1)
    assert torch.allclose(per_state.mean(dim=1).squeeze(1), 0.5 * s.squeeze(1), atol=0.05)
    with pytest.raises(ValueError, match="task-conditioned"):
        OnePassBehavior(1, 1, num_task_slots=4).sample(s)


def test_one_pass_acting_is_a_learner_option_that_survives_a_checkpoint(datasets, tmp_path):
    """one_pass.enabled fits the IQN in the behavior phase on the behavior model's rows; acting.candidates: iqn
    draws the candidates from it (no ODE solve), from the learner and from a reloaded checkpoint alike; asking
    for iqn without the model is refused with the key named."""
    from cugro_ros.core.cugro.checkpoint import write_checkpoint
    from cugro_ros.core.cugro.config import ConfigError
    from cugro_ros.core.cugro.one_pass import OnePassBehavior
    from cugro_ros.core.cugro.policy import CuGROPolicy

    overrides = {"behavior.task_conditioned": True, "one_pass.enabled": True, "one_pass.steps": 30,
                 "one_pass.hidden": [32, 32], "acting.candidates": "iqn"}
    learner = _run("cugro", datasets, 2, overrides)
    assert isinstance(learner.one_pass, OnePassBehavior) and learner.one_pass.task_conditioned
    fit = learner.history[-1]["phases"]["behavior"]
    assert fit["one_pass_fit"]["steps"] == 30 and fit["one_pass_fit"]["samples"] == 30 * 256
    calls = []
    original = learner.behavior.sample
    learner.behavior.sample = lambda *a, **k: calls.append(1) or original(*a, **k)
    obs = datasets[1].obs[:5]
    a = learner.act_batch(obs, 1, generator=torch.Generator().manual_seed(2))
    assert calls == [] and a.shape == (5, datasets[1].act_dim) and np.all(np.isfinite(a))
    rec = learner.records[1]
    assert np.all(a >= np.asarray(rec.action_low) - 1e-9) and np.all(a <= np.asarray(rec.action_high) + 1e-9)
    path = tmp_path / "ckpt"
    write_checkpoint(path, learner.manifest(), learner.weights(), None)
    policy = CuGROPolicy.from_checkpoint(path)
    b = policy.learner.act_batch(obs, 1, generator=torch.Generator().manual_seed(2))
    np.testing.assert_allclose(a, b, atol=1e-6)
    policy.set_acting(candidates="diffusion")         # the same checkpoint acts through the ODE as well
    assert np.all(np.isfinite(policy.act_batch(obs, 1)))
    with pytest.raises(ConfigError, match="acting.candidates.*one_pass.enabled"):
        load_config("test", {"acting.candidates": "iqn"})


def test_weight_averaging_leaves_the_average_of_the_iterates_and_off_leaves_the_last():
    from cugro_ros.core.cugro.loops import fit
    from cugro_ros.core.progress import ProgressLog

    # A weight pulled toward 0 by a noisy gradient: the last iterate wanders with the noise, an
    # average of many iterates sits closer to the optimum (RMS over 16 noise seeds).
    def run(ema, seed):
        w = torch.nn.Parameter(torch.tensor([3.0]))
        g = torch.Generator().manual_seed(seed)

        def step():
            return ((w - torch.randn(1, generator=g)) ** 2).sum(), 1
        fit(step, [w], 1000, 0.05, 0.0, "toy", ProgressLog(enabled=False), ema=ema)
        return float(w.detach())

    last = np.sqrt(np.mean([run(0.0, s) ** 2 for s in range(16)]))
    averaged = np.sqrt(np.mean([run(0.99, s) ** 2 for s in range(16)]))
    assert averaged < last / 2, (averaged, last)
    # The average starts from the first weights: with few steps it still remembers them.
    w = torch.nn.Parameter(torch.tensor([3.0]))
    fit(lambda: (((w - 0.0) ** 2).sum(), 1), [w], 5, 0.5, 0.0, "toy", ProgressLog(enabled=False), ema=0.99)
    assert float(w.detach()) > 2.5


def test_behavior_weight_averaging_is_a_setting_that_changes_the_weights(datasets):
    from cugro_ros.core.cugro.config import ConfigError

    plain = _run("cugro", datasets, n=1)
    averaged = _run("cugro", datasets, n=1, overrides={"behavior.ema": 0.9})
    a = dict(plain.behavior.named_parameters())
    b = dict(averaged.behavior.named_parameters())
    assert any(not torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ConfigError, match="behavior.ema"):
        load_config("test", {"behavior.ema": 1.0})
