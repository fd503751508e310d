"""SAC and TD3 (core/agents): losses go down, runs are reproducible, the loop's warm-up is honoured."""

import math

import numpy as np
import pytest
import torch

from cugro_ros.core.agents import (
    SAC,
    TD3,
    AgentLoop,
    ReplayBuffer,
    SACConfig,
    TD3Config,
    default_agent,
    make_agent,
    make_config,
    resolve_agent,
)
from cugro_ros.core.simulation import Transition

torch.set_num_threads(1)
OBS, ACT = 5, 2
LOW, HIGH = np.array([-1.0, 0.0]), np.array([1.0, 2.0])


def _filled_buffer(n=300, seed=0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(OBS, ACT, capacity=8)
    for i in range(n):
        obs = rng.normal(size=OBS)
        action = rng.uniform(LOW, HIGH)
        reward = float(obs[0] - (action[0] - 0.5) ** 2)  # a learnable reward
        buf.add(obs, action, reward, rng.normal(size=OBS), i % 50 == 49, False, i // 50, i % 50)
    return buf


def _agent(kind, seed=0, **overrides):
    config = make_config(kind, {"hidden": (32, 32), "batch_size": 64, **overrides})
    return make_agent(kind, OBS, ACT, LOW, HIGH, config, seed=seed)


@pytest.mark.parametrize("kind", ["sac", "td3"])
def test_critic_loss_drops_on_a_fixed_batch(kind):
    agent = _agent(kind, critic_lr=1e-3)
    batch = _filled_buffer().sample(64, np.random.default_rng(1))
    losses = [agent.update(batch)["qf_loss"] for _ in range(100)]
    assert np.all(np.isfinite(losses))
    assert np.mean(losses[-10:]) < 0.25 * np.mean(losses[:3])  # measured: about 0.1


@pytest.mark.parametrize("kind", ["sac", "td3"])
def test_same_seed_same_weights_and_actions(kind):
    def run(seed):
        agent = _agent(kind, seed=seed)
        buf, rng = _filled_buffer(), np.random.default_rng(seed)
        for _ in range(20):
            agent.update(buf.sample(64, rng))
        return agent, [agent.act(np.ones(OBS)) for _ in range(3)]

    (a, acts_a), (b, acts_b), (c, _) = run(3), run(3), run(4)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert sa.keys() == sb.keys()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)
    np.testing.assert_array_equal(acts_a, acts_b)


def test_construction_leaves_the_global_torch_rng_alone():
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    _agent("sac"), _agent("td3")
    torch.testing.assert_close(torch.rand(3), expected)


@pytest.mark.parametrize("kind", ["sac", "td3"])
def test_actions_stay_in_bounds_and_evaluation_is_deterministic(kind):
    agent = _agent(kind)
    rng = np.random.default_rng(0)
    actions = np.array([agent.act(rng.normal(size=OBS) * 10) for _ in range(200)])
    assert actions.shape == (200, ACT) and actions.dtype == np.float64
    assert np.all(actions >= LOW) and np.all(actions <= HIGH)
    obs = rng.normal(size=OBS)
    np.testing.assert_array_equal(agent.act(obs, deterministic=True), agent.act(obs, deterministic=True))
    assert not np.array_equal(agent.act(obs), agent.act(obs))  # exploration noise


def test_sac_log_prob_matches_torch_distributions():
    agent = _agent("sac")
    obs = torch.randn(16, OBS)
    gen_state = agent.generator.get_state()
    action, log_prob = agent.actor.sample(obs, agent.generator)
    agent.generator.set_state(gen_state)
    mean, log_std = agent.actor(obs)
    eps = torch.randn(mean.shape, generator=agent.generator)
    x = mean + log_std.exp() * eps
    base = torch.distributions.Normal(mean, log_std.exp()).log_prob(x)
    scale = agent.actor.action_scale
    expected = (base - torch.log(scale * (1 - torch.tanh(x) ** 2) + 1e-6)).sum(1, keepdim=True)
    torch.testing.assert_close(log_prob, expected)
    torch.testing.assert_close(action, torch.tanh(x) * scale + agent.actor.action_bias)


def test_sac_alpha_is_tuned_only_with_autotune():
    buf, rng = _filled_buffer(), np.random.default_rng(0)
    tuned, fixed = _agent("sac"), _agent("sac", autotune=False)
    assert tuned.alpha == pytest.approx(0.2) and fixed.alpha == pytest.approx(0.2)
    for _ in range(10):
        batch = buf.sample(64, rng)
        tuned.update(batch)
        fixed.update(batch)
    assert tuned.alpha != pytest.approx(0.2, abs=1e-6)
    assert fixed.alpha == pytest.approx(0.2)


def test_td3_actor_and_targets_update_every_policy_delay():
    agent = _agent("td3")
    buf, rng = _filled_buffer(), np.random.default_rng(0)
    snapshots = []
    for _ in range(4):
        agent.update(buf.sample(64, rng))
        snapshots.append(agent.state_dict())
    changed = [not torch.equal(snapshots[i]["actor.net.0.weight"], snapshots[i + 1]["actor.net.0.weight"])
               for i in range(3)]
    assert changed == [False, True, False]  # updates 0 and 2 move the actor (policy delay 2)
    assert torch.equal(snapshots[0]["qf1_target.net.0.weight"], snapshots[1]["qf1_target.net.0.weight"])


def test_table_hyperparameters_are_the_defaults():
    sac, td3 = SACConfig(), TD3Config()
    assert (sac.critic_lr, sac.actor_lr, sac.alpha_lr, sac.alpha, sac.batch_size, sac.gamma, sac.tau) == (
        1e-4, 1e-4, 1e-4, 0.2, 256, 0.99, 0.01)
    assert (td3.critic_lr, td3.actor_lr, td3.batch_size, td3.gamma, td3.tau, td3.policy_delay, td3.policy_noise,
            td3.noise_clip, td3.exploration_noise) == (1e-3, 1e-4, 256, 0.99, 0.01, 2, 0.2, 0.5, 0.1)
    assert sac.hidden == td3.hidden == (256, 256)
    assert default_agent("halfcheetah_vel") == "td3" and default_agent("hopper_vel") == "sac"
    assert resolve_agent("auto", "walker_params") == "sac" and resolve_agent("td3", "hopper_vel") == "td3"
    assert isinstance(make_agent("sac", OBS, ACT, LOW, HIGH), SAC) and isinstance(make_agent("td3", 3, 1, -1, 1), TD3)


def test_bad_hyperparameters_are_named():
    with pytest.raises(ValueError, match="learning_rate"):
        make_config("sac", {"learning_rate": 1e-3})
    # typed like every other config (core.profiles.build_dataclass): the key and what it must be
    with pytest.raises(ValueError, match=r"'td3.hidden\[1\]' must be an integer, got 'x'"):
        make_config("td3", {"hidden": [64, "x"]})
    with pytest.raises(ValueError, match="'gac.critic_lr' must be a finite number"):
        make_config("gac", {"critic_lr": float("nan")})
    assert make_config("sac", {"hidden": [32, 32], "critic_lr": "3e-4"}).hidden == (32, 32)
    with pytest.raises(ValueError, match="unknown agent 'a2c'"):
        resolve_agent("a2c", "hopper_vel")


def test_replay_buffer_grows_and_keeps_order():
    buf = _filled_buffer(n=37)
    assert len(buf) == 37 and buf.capacity >= 37
    arrays = buf.arrays()
    np.testing.assert_array_equal(arrays["step"], np.arange(37) % 50)
    assert arrays["terminated"].dtype == np.bool_ and arrays["obs"].shape == (37, OBS)
    batch = buf.sample(10, np.random.default_rng(0))
    assert batch.obs.shape == (10, OBS) and batch.rewards.shape == (10, 1) and batch.obs.dtype == torch.float32
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(OBS, ACT).sample(4, np.random.default_rng(0))


def test_loop_warms_up_with_uniform_actions_then_updates():
    agent = _agent("td3")
    loop = AgentLoop(agent, OBS, ACT, LOW, HIGH, warmup_steps=20, batch_size=16, seed=0, updates_per_step=2)
    rng = np.random.default_rng(5)
    warmup_actions = []
    for i in range(30):
        obs = rng.normal(size=OBS)
        action = loop.act(obs)
        if i < 20:
            warmup_actions.append(action)
        info = loop.observe(Transition(i, 0, i, obs, action, 1.0, obs, False, i == 29, float("nan")))
        assert (info is None) == (i < 19), i
    assert loop.stats.updates == 2 * 11 and agent.updates == 22
    assert loop.stats.episodes == 1 and loop.stats.last_episode_return == pytest.approx(30.0)
    warmup_actions = np.array(warmup_actions)
    assert np.all(warmup_actions >= LOW) and np.all(warmup_actions <= HIGH)
    assert warmup_actions[:, 1].max() > 1.0  # uniform over [0, 2], not the agent's tanh around 1
    assert not math.isnan(loop.stats.last_update["qf_loss"])


def test_soft_update_is_polyak_averaging():
    from cugro_ros.core.agents.networks import mlp, soft_update

    source, target = mlp(3, 2, (4,)), mlp(3, 2, (4,))
    before = [p.detach().clone() for p in target.parameters()]
    soft_update(target, source, 0.01)
    for old, new, s in zip(before, target.parameters(), source.parameters(), strict=True):
        torch.testing.assert_close(new, 0.01 * s + 0.99 * old)
    with pytest.raises(ValueError, match="parameters"):
        soft_update(mlp(3, 2, (4, 4)), source, 0.5)
