import numpy as np
import pytest

from cugro_ros.core.simulation import ActionError, SimulationDiverged, TaskSimulator
from cugro_ros.core.tasks import TaskSpec, reference_tasks


def _spec(horizon=5):
    return TaskSpec("halfcheetah_vel", 0, {"goal_velocity": 1.0}, horizon=horizon)


def test_episodes_roll_over_with_seeds():
    sim = TaskSimulator(_spec(), seed=10)
    ts = [sim.step(np.zeros(6)) for _ in range(12)]
    assert [t.seq for t in ts] == list(range(12))
    assert [t.episode for t in ts] == [0] * 5 + [1] * 5 + [2] * 2
    assert [t.step for t in ts[:6]] == [0, 1, 2, 3, 4, 0]
    assert ts[4].truncated and not ts[3].truncated
    np.testing.assert_array_equal(ts[3].next_obs, ts[4].obs)
    again = TaskSimulator(_spec(), seed=10)
    first = again.step(np.zeros(6))
    np.testing.assert_array_equal(first.obs, ts[0].obs)
    assert ts[4].episode_return == pytest.approx(sum(t.reward for t in ts[:5]))


def test_pack_round_trip():
    sim = TaskSimulator(_spec(), seed=0)
    t = sim.step(np.full(6, 0.5))
    fields = sim.layout.unpack(sim.pack(t))
    np.testing.assert_array_equal(fields["obs"], t.obs)
    np.testing.assert_array_equal(fields["action"], t.action)
    assert fields["reward"] == t.reward and fields["seq"] == 0


@pytest.mark.parametrize("action, match", [(np.zeros(5), "6"), ([0, 0, 0, 0, 0, np.nan], "NaN"),
                                            (np.full(6, 2.0), "bounds")])
def test_bad_actions_are_rejected(action, match):
    sim = TaskSimulator(_spec(), seed=0)
    with pytest.raises(ActionError, match=match):
        sim.step(action)
    assert sim.seq == 0  # nothing was stepped


def test_clipping_mode():
    sim = TaskSimulator(_spec(), seed=0, clip_actions=True)
    t = sim.step(np.full(6, 3.0))
    np.testing.assert_array_equal(t.action, np.ones(6))


def test_a_diverged_step_is_dropped_and_a_new_episode_starts(monkeypatch):
    sim = TaskSimulator(reference_tasks("hopper_vel", 1, horizon=20)[0], seed=4)
    sim.step(np.zeros(3))
    real_step = sim.env.step

    def blow_up(action):
        obs, reward, terminated, truncated, info = real_step(action)
        return np.full_like(obs, np.nan), reward, terminated, truncated, info

    monkeypatch.setattr(sim.env, "step", blow_up)
    with pytest.raises(SimulationDiverged, match="episode 0 step 1 .* episode 1 started"):
        sim.step(np.zeros(3))
    monkeypatch.setattr(sim.env, "step", real_step)
    t = sim.step(np.zeros(3))
    assert (t.seq, t.episode, t.step) == (1, 1, 0) and np.all(np.isfinite(sim.pack(t)))
    sim.close()
