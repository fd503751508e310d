"""The learner config: profiles load, the paper profile has Tables 5-6, bad YAML names the key."""

import pytest

from cugro_ros.core.cugro.config import ConfigError, CuGROConfig, load_config, parse_override


@pytest.mark.parametrize("profile", ["test", "cpu", "paper"])
def test_profiles_load(profile):
    config = load_config(profile)
    assert config.profile == profile
    assert CuGROConfig.from_dict(config.to_dict()) == config   # round trip through plain data


def test_paper_profile_matches_tables_5_and_6():
    c = load_config("paper")
    for g in (c.behavior, c.state):
        assert (g.lr, g.batch_size, g.epochs) == (1e-4, 4096, 600)
        assert g.net.widths == [512, 256, 128]
    assert (c.diffusion.beta_min, c.diffusion.beta_max) == (0.1, 20.0)
    assert (c.replay.steps, c.replay.solver) == (100, "dpm_solver_3")
    assert (c.critic.batch_size, c.critic.epochs, c.critic.value_iterations, c.critic.hidden_dim) == (4096, 100, 1, 512)
    assert (c.acting.num_candidates, c.acting.alpha, c.acting.num_selected) == (32, 100.0, 4)
    assert c.critic.distill_lambda == 1.0 and c.replay.pseudo_ratio == 1.0


def _write(tmp_path, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


def test_unknown_key_is_named(tmp_path):
    with pytest.raises(ConfigError, match=r"bad.yaml: unknown key 'critic.hiden_dim'"):
        load_config(_write(tmp_path, "critic:\n  hiden_dim: 3\n"))
    with pytest.raises(ConfigError, match=r"unknown key 'behavior.net.width'"):
        load_config(_write(tmp_path, "behavior:\n  net: {width: [3]}\n"))


def test_wrong_type_and_range_are_named(tmp_path):
    with pytest.raises(ConfigError, match=r"'critic.steps' must be an integer"):
        load_config(_write(tmp_path, "critic: {steps: 1.5}\n"))
    with pytest.raises(ConfigError, match=r"'replay.solver' must be one of"):
        load_config(_write(tmp_path, "replay: {solver: euler}\n"))
    with pytest.raises(ConfigError, match=r"'acting.num_selected' must be in \[1, acting.num_candidates=8\]"):
        load_config(_write(tmp_path, "acting: {num_candidates: 8, num_selected: 9}\n"))
    with pytest.raises(ConfigError, match=r"'critic' must be a mapping"):
        load_config(_write(tmp_path, "critic: 3\n"))
    with pytest.raises(ConfigError, match=r"'normalization.policy_frame' must be one of"):
        load_config(_write(tmp_path, "normalization: {policy_frame: world}\n"))
    with pytest.raises(ConfigError, match=r"'max_tasks' must be in \[1, 10000\]"):
        load_config(_write(tmp_path, "max_tasks: 100000000\n"))
    with pytest.raises(ConfigError, match=r"'evaluation.seed' must be >= 0"):   # gymnasium refuses it at reset
        load_config(_write(tmp_path, "evaluation: {seed: -1}\n"))


def test_profiles_and_overrides():
    with pytest.raises(ConfigError, match="unknown config profile 'nope'"):
        load_config("nope")
    c = load_config("test", {"critic.steps": 7, "replay.pseudo_ratio": 2})
    assert c.critic.steps == 7 and c.replay.pseudo_ratio == 2.0
    with pytest.raises(ConfigError, match="override: unknown key 'critic.stepz'"):
        load_config("test", {"critic.stepz": 7})
    assert parse_override("critic.lr=1e-3") == ("critic.lr", 1e-3)
    assert parse_override("behavior.net.widths=[8, 4]") == ("behavior.net.widths", [8, 4])
