"""Critic targets (Monte-Carlo returns, per-task normalisation) and the multi-head critic."""

import numpy as np
import pytest
import torch

from cugro_ros.core.cugro.critic import MultiHeadCritic
from cugro_ros.core.cugro.returns import ReturnStats, episode_cuts, monte_carlo_returns, planned_returns


def test_monte_carlo_returns_by_hand():
    # Episode 0: 3 steps, terminated at the end; episode 1: 2 steps, truncated; episode 2: 2 steps,
    # its last row is the end of the dataset (no done flag).
    rewards = np.array([1.0, 2.0, 3.0, 10.0, 20.0, 5.0, 7.0])
    terminated = np.array([0, 0, 1, 0, 0, 0, 0], bool)
    truncated = np.array([0, 0, 0, 0, 1, 0, 0], bool)
    episode = np.array([0, 0, 0, 1, 1, 2, 2])
    g = 0.9
    cuts = episode_cuts(terminated, truncated, episode)
    assert cuts.tolist() == [False, False, True, False, True, False, True]
    expected = [1 + g * (2 + g * 3), 2 + g * 3, 3, 10 + g * 20, 20, 5 + g * 7, 7]
    np.testing.assert_allclose(monte_carlo_returns(rewards, cuts, g), expected)


def test_episode_change_without_done_is_a_cut():
    rewards = np.array([1.0, 1.0, 1.0])
    cuts = episode_cuts(np.zeros(3, bool), np.zeros(3, bool), np.array([4, 5, 5]))
    np.testing.assert_allclose(monte_carlo_returns(rewards, cuts, 0.5), [1.0, 1.5, 1.0])


def test_return_normalisation_uses_a_std_floor():
    stats = ReturnStats.fit(np.array([1.0, 3.0]), std_floor=0.1)
    assert (stats.mean, stats.scale) == (2.0, 1.0)
    np.testing.assert_allclose(stats.normalize([1.0, 3.0]), [-1.0, 1.0])
    flat = ReturnStats.fit(np.array([5.0, 5.0, 5.0]), std_floor=0.1)
    assert flat.scale == 0.1 and np.allclose(flat.normalize([5.0]), [0.0])
    assert ReturnStats.from_dict(stats.to_dict()) == stats


def test_planned_returns_take_the_better_of_value_and_return():
    rewards = np.array([1.0, 1.0, 1.0])
    cuts = np.array([False, False, True])
    g = 0.5
    low = planned_returns(rewards, cuts, np.full(3, -100.0), g)     # V never better: Monte-Carlo returns
    np.testing.assert_allclose(low, monte_carlo_returns(rewards, cuts, g))
    high = planned_returns(rewards, cuts, np.array([10.0, 10.0, 10.0]), g)
    np.testing.assert_allclose(high, [1 + g * 10, 1 + g * 10, 1.0])   # no bootstrap past the cut


def test_multi_head_critic_heads():
    torch.manual_seed(0)
    critic = MultiHeadCritic(5, 2, hidden_dim=16, num_layers=3, max_heads=3)
    assert len([m for m in critic.trunk if isinstance(m, torch.nn.Linear)]) == 3
    s, a = torch.randn(6, 5), torch.randn(6, 2)
    with pytest.raises(IndexError):
        critic(s, a, 0)
    critic.ensure_heads(2)
    q_all = critic.all_heads(s, a)
    assert q_all.shape == (6, 2)
    torch.testing.assert_close(critic(s, a, 1), q_all[:, 1])
    heads = torch.tensor([0, 1, 1, 0, 1, 0])
    torch.testing.assert_close(critic(s, a, heads), q_all[torch.arange(6), heads])
    critic.add_head()
    with pytest.raises(ValueError, match="max_heads=3"):
        critic.add_head()
