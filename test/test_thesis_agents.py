"""The thesis's agents (seed 002): each update checked on a problem with a known answer, the network
layouts against the thesis's parameter tables, and collection through the suite."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
import torch

from cugro_ros.cli import main as cugro_main
from cugro_ros.commands.collect import AGENT_KINDS
from cugro_ros.core.agents import AgentLoop, agent_kinds, make_agent
from cugro_ros.core.agents.networks import mlp
from cugro_ros.core.agents.replay import Batch
from cugro_ros.core.pump_turbine.agents import DQN, PPO, SARSA, TRPO, DQNConfig, PPOConfig, QLearning
from cugro_ros.core.pump_turbine.agents.on_policy import GaussianActor, Rollout, gae, gaussian_log_prob, value_network
from cugro_ros.core.pump_turbine.agents.ppo import clipped_surrogate
from cugro_ros.core.pump_turbine.agents.td_control import QLearningConfig, SARSAConfig
from cugro_ros.core.pump_turbine.agents.trpo import TRPOConfig, gaussian_kl
from cugro_ros.core.pump_turbine.agents.value_based import QCritic1, count_parameters
from cugro_ros.core.pump_turbine.training import episodes_to, moving_average, threshold_returns, train
from cugro_ros.core.simulation import Transition


def test_the_cli_lists_every_agent():
    assert set(AGENT_KINDS) == set(agent_kinds())


# -- the networks of Sec. 3.5, counted as Tables 3, 4 and 5 count them ------------------------------------------

@pytest.mark.parametrize("n, expected", [(64, 46017), (32, 11745), (16, 3057), (8, 825), (4, 237), (2, 75), (1, 27)])
def test_q_value_critic_1_has_table_3s_parameters(n, expected):
    assert count_parameters(QCritic1(2, 1, n)) == expected


@pytest.mark.parametrize("n, expected", [(256, 67074), (128, 17154), (32, 1218), (8, 114), (2, 18)])
def test_q_value_critic_2_has_table_4s_parameters(n, expected):
    assert count_parameters(mlp(2, 2, (n, n))) == expected


@pytest.mark.parametrize("n, actor, critic", [(256, 67074, 66817), (32, 1218, 1185), (24, 722, 697), (2, 18, 15)])
def test_actor_and_state_value_critic_have_table_5s_parameters(n, actor, critic):
    assert count_parameters(GaussianActor(2, 1, n)) == actor
    assert count_parameters(value_network(2, n)) == critic


# -- updates with known answers ------------------------------------------------------------------------------------

def chain_transition(s: int, a: int, episode: int, step: int) -> tuple[Transition, int]:
    """A 3-state chain: action 1 moves right, 0 stays; reaching state 2 pays 1 and ends the episode."""
    s_next = min(s + a, 2)
    r = 1.0 if s_next == 2 else 0.0
    eye = np.eye(3)
    t = Transition(0, episode, step, eye[s], np.array([float(a)]), r, eye[s_next], s_next == 2, False, r)
    return t, s_next


def test_q_learning_converges_to_the_optimal_q_of_a_3_state_chain():
    gamma = 0.9
    # Q*(s, a): from state 1, moving right pays 1 now; staying costs one step of discount
    q_star = np.array([[gamma ** 2, gamma], [gamma, 1.0]])
    agent = QLearning(3, 1, [0.0], [1.0], QLearningConfig(width=16, lr=3e-3, gamma=gamma, l2=0.0, epsilon=1.0,
                                                          epsilon_decay=0.0), seed=0)
    rng = np.random.default_rng(0)
    for episode in range(1500):          # a uniformly random behaviour: Q-learning is off-policy
        s = int(rng.integers(2))
        for step in range(20):
            t, s = chain_transition(s, int(rng.integers(2)), episode, step)
            agent.learn(t)
            if t.terminated:
                break
    q = np.stack([agent.q_values(np.eye(3)[s]).numpy() for s in (0, 1)])
    np.testing.assert_allclose(q, q_star, atol=0.05)


def test_sarsa_bootstraps_from_the_action_taken_next_not_the_greedy_one():
    agent = SARSA(3, 1, [0.0], [1.0], SARSAConfig(width=4, lr=1e-3, gamma=0.5, l2=0.0), seed=0)
    seen = []
    agent.td_step = lambda t, bootstrap: seen.append((t.step, bootstrap)) or {}
    eye = np.eye(3)
    t0 = Transition(0, 0, 0, eye[0], np.array([0.0]), 0.0, eye[1], False, False, 0.0)
    t1 = Transition(0, 0, 1, eye[1], np.array([1.0]), 1.0, eye[2], True, False, 1.0)
    assert agent.learn(t0) is None and not seen          # held back until A' is known
    agent.learn(t1)
    q1 = agent.q_values(eye[1])
    assert seen[0] == (0, pytest.approx(float(q1[1])))   # Q(S', A' = 1), the action of t1
    assert seen[1] == (1, 0.0)                           # terminated: no bootstrap


def test_dqns_target_network_is_held_fixed_between_syncs():
    cfg = DQNConfig(width=8, tau=1.0, target_update_every=5, l2=0.0)
    agent = DQN(2, 1, [0.0], [100.0], cfg, seed=0)
    g = torch.Generator().manual_seed(0)
    batch = Batch(torch.rand(16, 2, generator=g), torch.tensor([[0.0], [100.0]]).repeat(8, 1),
                  torch.rand(16, 1, generator=g), torch.rand(16, 2, generator=g), torch.zeros(16, 1))

    def target_state():
        return [p.detach().clone() for p in agent.target_net.parameters()]

    first = target_state()
    for i in range(1, 5):
        agent.update(batch)
        assert all(torch.equal(a, b) for a, b in zip(first, target_state(), strict=True)), f"moved after {i}"
    agent.update(batch)                      # the 5th update syncs (tau = 1: a copy)
    assert all(torch.equal(a, b.detach()) for a, b in zip(target_state(), agent.q_net.parameters(), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(first, target_state(), strict=True))


def test_dqns_loss_is_eq_27_against_the_target_network():
    agent = DQN(2, 1, [0.0], [1.0], DQNConfig(width=4, l2=0.0, gamma=0.9), seed=0)
    obs, next_obs = torch.rand(4, 2), torch.rand(4, 2)
    actions = torch.tensor([[0.0], [1.0], [1.0], [0.0]])
    rewards, terminated = torch.tensor([[1.0], [0.0], [2.0], [-1.0]]), torch.tensor([[0.0], [1.0], [0.0], [0.0]])
    with torch.no_grad():
        y = rewards[:, 0] + 0.9 * (1 - terminated[:, 0]) * agent.target_net(next_obs).max(dim=1).values
        q = agent.q_net(obs)[torch.arange(4), actions[:, 0].long()]
        expected = 0.5 * ((y - q) ** 2).mean()
    info = agent.update(Batch(obs, actions, rewards, next_obs, terminated))
    assert info["q_loss"] == pytest.approx(float(expected), rel=1e-6)


def test_ppos_clipped_objective_matches_hand_computed_values():
    ratio = torch.tensor([0.5, 0.5, 1.0, 1.5, 1.5, 0.9])
    adv = torch.tensor([-2.0, 2.0, 3.0, 2.0, -2.0, -1.0])
    # c = 0.2: r <= 0.8 with D < 0 -> 0.8 D; r >= 1.2 with D > 0 -> 1.2 D; otherwise r D (Eq. 37)
    expected = torch.tensor([0.8 * -2.0, 0.5 * 2.0, 3.0, 1.2 * 2.0, 1.5 * -2.0, 0.9 * -1.0])
    torch.testing.assert_close(clipped_surrogate(ratio, adv, 0.2), expected)
    # and it is the usual min(r D, clip(r) D)
    torch.testing.assert_close(clipped_surrogate(ratio, adv, 0.2),
                               torch.minimum(ratio * adv, ratio.clamp(0.8, 1.2) * adv))


def test_gaussian_log_prob_entropy_and_kl_agree_with_torch_distributions():
    mean, std, u = torch.tensor([[0.1, -0.3]]), torch.tensor([[0.5, 1.2]]), torch.tensor([[0.4, 0.0]])
    d = torch.distributions.Normal(mean, std)
    torch.testing.assert_close(gaussian_log_prob(u, mean, std), d.log_prob(u).sum(1))
    d1 = torch.distributions.Normal(mean + 0.2, std * 1.5)
    torch.testing.assert_close(gaussian_kl(mean, std, mean + 0.2, std * 1.5),
                               torch.distributions.kl_divergence(d, d1).sum(1))


def test_gae_with_lambda_1_is_the_bootstrapped_return_minus_the_value():
    r = torch.tensor([1.0, 0.0, 2.0, 1.0])
    v = torch.tensor([0.5, 0.2, 0.1, 0.3])
    v_next = torch.tensor([0.2, 0.1, 9.0, 0.7])
    ends = torch.tensor([0.0, 0.0, 1.0, 1.0])      # step 2 ends an episode by truncation: bootstrap V(s') = 9
    term = torch.zeros(4)
    g, gamma = [0.0] * 4, 0.9
    g[3] = 1.0 + gamma * 0.7
    g[2] = 2.0 + gamma * 9.0
    g[1] = 0.0 + gamma * g[2]
    g[0] = 1.0 + gamma * g[1]
    torch.testing.assert_close(gae(r, v, v_next, term, ends, gamma, 1.0), torch.tensor(g) - v)


def test_a_trpo_step_keeps_the_kl_within_its_limit_and_improves_the_surrogate():
    agent = TRPO(2, 1, [0.0], [100.0], TRPOConfig(horizon=64, kl_limit=0.005, entropy_weight=0.0), seed=0)
    g = torch.Generator().manual_seed(1)
    obs = torch.rand(64, 2, generator=g)
    with torch.no_grad():
        mean, std = agent.actor(obs)
    u = mean + std * torch.randn(64, 1, generator=g)
    r = Rollout(obs, u, (u[:, 0] > mean[:, 0]).float(), torch.rand(64, 2, generator=g), torch.zeros(64), torch.ones(64))
    info = agent.update_from(r)
    assert 0 < info["kl"] <= 0.005 and info["step_fraction"] > 0
    with torch.no_grad():
        new_mean, new_std = agent.actor(obs)
        assert float(gaussian_kl(mean, std, new_mean, new_std).mean()) <= 0.005 + 1e-6
        # rewarded where u was above the mean: the update moves the mean up
        assert float((new_mean - mean).mean()) > 0


def test_ppo_uses_the_actions_it_drew_before_clipping_and_updates_after_its_horizon():
    agent = PPO(2, 1, [0.0], [100.0], PPOConfig(horizon=8, batch_size=4), seed=0)
    infos = []
    for step in range(8):
        obs = np.array([0.1 * step, 0.0])
        action = agent.act(obs)
        drawn = agent._drawn[1].copy()
        assert np.all((0 <= action) & (action <= 100))
        infos.append(agent.learn(Transition(0, 0, step, obs, action, 1.0, obs, False, step == 7, float(step))))
        if step < 7:
            np.testing.assert_array_equal(agent._steps[-1][1], drawn.astype(np.float32))
    assert infos[:7] == [None] * 7 and infos[7] is not None and agent.updates == 1


def test_the_loop_hands_an_online_agent_only_its_own_transitions():
    agent = make_agent("sarsa", 2, 1, [0.0], [100.0])
    seen = []
    agent.learn = lambda t: seen.append(t.step) or None
    loop = AgentLoop(agent, 2, 1, [0.0], [100.0], warmup_steps=3, batch_size=1, seed=0)
    for step in range(6):
        action = loop.act(np.zeros(2))
        assert float(action[0]) in (0.0, 100.0)            # warm-up draws levels too
        loop.observe(Transition(0, 0, step, np.zeros(2), action, 0.0, np.zeros(2), False, False, 0.0))
    assert seen == [3, 4, 5]


# -- the training driver -----------------------------------------------------------------------------------------

def test_thresholds_and_episodes_to_follow_table_6():
    levels = threshold_returns("discrete")
    low, high = -97.607, 94.546
    assert levels[0.99] == pytest.approx(low + 0.99 * (high - low), abs=0.01)
    avg = moving_average([0.0] * 14 + [15.0] * 15, window=15)
    assert avg[14] == pytest.approx(1.0) and avg[-1] == pytest.approx(15.0)
    assert episodes_to(avg, 15.0) == 29 and episodes_to(avg, 16.0) is None


@pytest.mark.parametrize("kind", ["dqn", "q_learning", "sarsa", "ac", "ppo", "trpo"])
def test_every_thesis_agent_trains_on_its_set_up_deterministically(kind):
    overrides = {"horizon": 64} if kind in ("ppo", "trpo") else {}
    a = train(kind, 3, seed=4, overrides=overrides)
    b = train(kind, 3, seed=4, overrides=overrides)
    assert len(a.returns) == 3 and a.returns == b.returns and all(np.isfinite(a.returns))
    assert a.agent.updates > 0


def test_a_trained_policy_is_validated_on_unseen_set_ups():
    from cugro_ros.core.pump_turbine.training import evaluate

    agent = train("dqn", 2, seed=0).agent
    ev = evaluate(agent, "discrete", h_init=0.4)
    assert len(ev["heights"]) == 122 and ev["heights"][0] == pytest.approx(0.4) and np.isfinite(ev["return"])
    assert ev["reached_band_at_s"] == 0.0 and isinstance(ev["held_band"], bool)   # 0.4 m starts in the band
    with pytest.raises(ValueError, match="guide_vane"):
        evaluate(agent, "discrete", guide_vane=0.5)


def test_dqn_learns_to_blow_out_better_than_doing_nothing():
    # 80 episodes is far from the thesis's ~500; a random policy returns about -194, no air -97.6
    result = train("dqn", 80, seed=0)
    assert result.best_average > -90.0, result.returns[-10:]


@pytest.mark.parametrize("agent", ["dqn", "ppo"])
def test_collect_writes_a_dataset_with_a_thesis_agent(tmp_path, agent):
    out = tmp_path / agent
    assert cugro_main(["collect", "--family", "pump_turbine", "--tasks", "1", "--profile", "test", "--agent", agent,
                       "--out", str(out)]) == 0
    files = sorted(out.glob("*.mcap"))
    info = subprocess.run([sys.executable, "-m", "cugro_ros.cli", "dataset", "info", str(files[0])],
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0, info.stderr
    assert "transitions   400" in info.stdout and "obs_dim 2  act_dim 1" in info.stdout
    if agent == "dqn":
        from cugro_ros.core.data import read_dataset

        ds = read_dataset(files)
        assert set(np.unique(ds.actions)) <= {0.0, 100.0}      # the discrete action set, Eq. 43


def test_value_based_agents_refuse_a_multi_dimensional_action():
    with pytest.raises(ValueError, match="one action dimension"):
        make_agent("dqn", 17, 6, [-1.0] * 6, [1.0] * 6)


def test_bad_hyperparameters_are_refused():
    for kind, bad in itertools.product(["dqn", "ppo", "trpo", "ac", "sarsa"], [{"gamma": 2.0}]):
        with pytest.raises(ValueError):
            make_agent(kind, 2, 1, [0.0], [1.0], agent_kinds()[kind].config(**bad))


def test_a_study_writes_its_numbers_and_plots_and_resumes(tmp_path, capsys):
    import json

    out = tmp_path / "study"
    args = ["pump-turbine", "study", "algorithms", "--out", str(out), "--seeds", "0", "--episodes", "2",
            "--only", "D4.6,C4.6"]
    assert cugro_main(args) == 0
    doc = json.loads((out / "study.json").read_text())
    assert set(doc["experiments"]) == {"D4.6", "C4.6"} and doc["episodes"] == {"D4.6": 2, "C4.6": 2}
    d46 = doc["experiments"]["D4.6"]
    assert d46["learnable_parameters"] == 1218 and len(d46["runs"][0]["returns"]) == 2
    assert set(d46["validation"]) == {"height 0.16", "height 0.4", "height 0.65", "opening 0.006", "opening 0.014",
                                      "opening 0.034"}
    assert (out / "algorithms_curves.png").stat().st_size > 0
    capsys.readouterr()
    assert cugro_main(args) == 0                               # everything done: resumes without training
    assert "2 done, 0 to run" in capsys.readouterr().out
    assert cugro_main(["pump-turbine", "study", "algorithms", "--out", str(out), "--only", "D9.9"]) == 2


def test_the_learning_rate_grid_is_laid_out_by_actor_and_critic_rate():
    from cugro_ros.runs.pump_turbine_study_tables import learning_rate_grid

    def cell(a, c, best):
        return {"agent": "ppo", "overrides": {"actor_lr": a, "critic_lr": c},
                "summary": {"best_average": {"mean": best}}}

    doc = {"experiments": {"C2.1": cell(1e-5, 1e-5, -170.0), "C2.2": cell(1e-5, 1e-4, -160.0),
                           "C2.7": cell(1e-4, 1e-4, 25.0), "D2.1": {"agent": "dqn", "overrides": {"lr": 0.1},
                                                                    "summary": {"best_average": {"mean": 1.0}}}}}
    actor, critic, best = learning_rate_grid(doc)
    assert actor == [1e-5, 1e-4] and critic == [1e-5, 1e-4]
    assert best[0, 0] == -170.0 and best[0, 1] == -160.0 and best[1, 1] == 25.0 and np.isnan(best[1, 0])
    del doc["experiments"]["C2.7"]
    assert learning_rate_grid(doc) is None                      # one actor rate: no grid to draw


# -- the options that follow MATLAB's PPO (issue 49) -----------------------------------------------------------

def test_the_actors_std_in_action_units_is_the_normalised_one_divided_by_the_action_scale():
    obs = torch.tensor([[0.3, -0.2], [-0.9, 0.8]])
    ours = PPO(2, 1, [0.0], [100.0], PPOConfig(), seed=3)
    matlab = PPO(2, 1, [0.0], [100.0], PPOConfig(std_units="action"), seed=3)
    with torch.no_grad():
        mean_ours, std_ours = ours.actor(obs)
        mean_matlab, std_matlab = matlab.actor(obs)
    torch.testing.assert_close(mean_matlab, mean_ours)                    # the same network, the same mean
    torch.testing.assert_close(std_matlab, std_ours / 50.0)              # sigma_u = softplus / scale (50 % air)
    assert 0.005 < float(std_matlab.max()) < 0.03                        # about softplus(0) = 0.69 % air
    draws = np.array([matlab.act(np.array([0.3, -0.2])) for _ in range(200)])
    assert draws.std() < 3.0 < 10.0 < np.array([ours.act(np.array([0.3, -0.2])) for _ in range(200)]).std()


def test_an_unbounded_mean_is_the_raw_output_and_the_env_action_is_clipped():
    obs = torch.tensor([[0.9, 0.9], [-0.5, -0.4]])
    bounded = PPO(2, 1, [0.0], [100.0], PPOConfig(), seed=1)
    linear = PPO(2, 1, [0.0], [100.0], PPOConfig(mean_path="linear"), seed=1)
    with torch.no_grad():
        linear.actor.net[-1].bias[0] += 3.0                               # push the raw mean beyond the bounds
        bounded.actor.net[-1].bias[0] += 3.0
        raw = linear.actor.net(obs)[:, 0]
        torch.testing.assert_close(linear.actor(obs)[0][:, 0], raw)
        torch.testing.assert_close(bounded.actor(obs)[0][:, 0], torch.tanh(raw))
    assert float(raw.min()) > 1.0
    assert float(linear.act(np.array([0.9, 0.9]), deterministic=True)[0]) == 100.0   # clipped to full air
    assert float(bounded.act(np.array([0.9, 0.9]), deterministic=True)[0]) < 100.0


def test_glorot_init_zeroes_the_biases_and_bounds_the_weights():
    from cugro_ros.core.pump_turbine.agents.trpo import TRPO as TRPOAgent

    for agent in (PPO(2, 1, [0.0], [100.0], PPOConfig(init="glorot"), seed=0),
                  TRPOAgent(2, 1, [0.0], [100.0], TRPOConfig(init="glorot"), seed=0)):
        for net in (agent.actor, agent.critic):
            layers = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
            assert all(float(m.bias.detach().abs().max()) == 0.0 for m in layers)
            assert all(float(m.weight.detach().abs().max()) <= (6.0 / (m.in_features + m.out_features)) ** 0.5
                       for m in layers)
    default = PPO(2, 1, [0.0], [100.0], PPOConfig(), seed=0)
    assert any(float(m.bias.detach().abs().max()) > 0
               for m in default.actor.modules() if isinstance(m, torch.nn.Linear))


def test_unknown_std_units_or_init_are_refused():
    from cugro_ros.core.agents import make_config

    for bad in ({"std_units": "percent"}, {"init": "he"}, {"mean_path": "sigmoid"}):
        with pytest.raises(ValueError, match="std_units|init|mean_path"):
            make_config("ppo", bad)
    with pytest.raises(ValueError, match="unknown"):
        make_config("ppo", {"std_scale": 1.0})


def test_ppo_updates_at_each_episodes_end_when_asked_as_matlabs_ppo_does():
    def run(config):
        agent = PPO(2, 1, [0.0], [100.0], config, seed=0)
        infos = []
        for step in range(6):                                            # two episodes of 3 steps
            obs = np.array([0.1 * step, 0.0])
            infos.append(agent.learn(Transition(0, step // 3, step % 3, obs, agent.act(obs), 1.0, obs, False,
                                                step % 3 == 2, 0.0)))
        return agent, infos

    agent, infos = run(PPOConfig(update_at_episode_end=True))
    assert [i is not None for i in infos] == [False, False, True, False, False, True] and agent.updates == 2
    agent, infos = run(PPOConfig())                                     # ours: 512 steps across episodes
    assert all(i is None for i in infos) and agent.updates == 0


def test_the_matlab_study_changes_one_difference_at_a_time_from_the_thesiss_ppo():
    from cugro_ros.core.agents import make_config
    from cugro_ros.runs.pump_turbine_studies import THESIS_PPO, _percent_keys, studies
    from cugro_ros.runs.pump_turbine_study_tables import _range_of

    exps = {e.name: e for e in studies()["matlab"]}
    assert exps["M0"].overrides == THESIS_PPO and exps["M0"].sample_time == 1.0
    for name in ("M1", "M2", "M3"):      # exactly one key more than the thesis's settings
        assert len(set(exps[name].overrides) - set(THESIS_PPO)) == 1, name
    assert exps["M4"].overrides == THESIS_PPO and exps["M4"].sample_time == 0.25
    for e in exps.values():              # every override is a real setting of its agent's config
        make_config(e.agent, e.overrides)
    low, high = _range_of(_percent_keys(threshold_returns("continuous")))
    assert low == pytest.approx(-97.61, abs=0.02) and high == pytest.approx(92.66, abs=0.02)


def test_the_pid_replayed_for_fig_15_is_the_continuous_optimum():
    from cugro_ros.core.pump_turbine.training import reference_returns
    from cugro_ros.runs.pump_turbine_study_plots import pid_trajectory

    heights, air, total = pid_trajectory(1.0)
    assert len(heights) == 122 and len(air) == 121
    assert total == pytest.approx(reference_returns("continuous")[1], abs=1e-3)   # float32 observations
    assert max(air) == pytest.approx(100.0) and min(air) == 0.0 and heights[-1] < 0.639


def test_the_matlab_study_stores_the_policy_and_draws_it_against_the_pid(tmp_path, capsys):
    import json

    out = tmp_path / "matlab"
    assert cugro_main(["pump-turbine", "study", "matlab", "--out", str(out), "--seeds", "0", "--episodes", "2",
                       "--only", "M0"]) == 0
    printed = capsys.readouterr().out
    assert "the differences from MATLAB's PPO" in printed and "| M0 | ppo | C4.6" in printed
    run = json.loads((out / "runs" / "M0_seed0.json").read_text())
    assert len(run["nominal"]["heights"]) == 122 and len(run["nominal"]["air"]) == 121
    assert len(run["validation"]["heights"]["0.4"]["air"]) == 121
    assert (out / "matlab_M0_policy_vs_pid.png").stat().st_size > 0
