"""The learner config: profiles load, the paper profile has Tables 5-6, bad YAML names the key."""

import pytest

from cugro_ros.core.cugro.config import ConfigError, CuGROConfig, load_config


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


# Keys that another key overrides: refused with both keys named (config.ineffective_keys)

MOOT = [  # (overrides on the `test` profile, the refused key, the key that overrides it)
    ({"behavior.epochs": 5.0, "behavior.steps": 7}, "behavior.steps", "behavior.epochs"),
    ({"state.epochs": 5.0, "state.steps": 7}, "state.steps", "state.epochs"),
    ({"critic.epochs": 5.0, "critic.steps": 7}, "critic.steps", "critic.epochs"),
    ({"one_pass.enabled": True, "one_pass.epochs": 5.0, "one_pass.steps": 7}, "one_pass.steps", "one_pass.epochs"),
    ({"one_pass.steps": 7}, "one_pass.steps", "one_pass.enabled"),
    ({"one_pass.hidden": [8]}, "one_pass.hidden", "one_pass.enabled"),
    ({"behavior.condition_dropout": 0.2}, "behavior.condition_dropout", "behavior.task_conditioned"),
    ({"critic.distill_lambda": 0.0, "critic.pseudo_batch_size": 8}, "critic.pseudo_batch_size",
     "critic.distill_lambda"),
    ({"distributed.lr_scaling": "sqrt"}, "distributed.lr_scaling", "distributed.batch_mode"),
    ({"one_pass.enabled": True, "acting.candidates": "iqn", "acting.steps": 3}, "acting.steps", "acting.candidates"),
    ({"one_pass.enabled": True, "acting.candidates": "iqn", "acting.solver": "dpm_solver_3"}, "acting.solver",
     "acting.candidates"),
    ({"state.newest_first_epochs": 2.0}, "state.newest_first_epochs", None),
    ({"state.condition_dropout": 0.2}, "state.condition_dropout", None),
    ({"state.task_conditioned": True}, "state.task_conditioned", None),
    ({"behavior.train_on_final_task": False}, "behavior.train_on_final_task", None),
]


@pytest.mark.parametrize(("overrides", "key", "by"), MOOT, ids=[m[1] + (f"-{m[2]}" if m[2] else "") for m in MOOT])
def test_a_key_another_key_overrides_is_refused_with_both_named(overrides, key, by):
    with pytest.raises(ConfigError, match=rf"^override: {key}=\S+ has no effect: " + (rf"{by}=" if by else "")):
        load_config("test", overrides)
    with pytest.raises(ConfigError, match=rf"{key}=\S+ has no effect"):   # a config's replace judges it too
        load_config("test").replace(**overrides)


def test_the_steps_of_an_override_over_a_file_epochs_are_refused_unless_it_sets_epochs_null(tmp_path):
    path = _write(tmp_path, "behavior: {epochs: 120}\n")
    with pytest.raises(ConfigError, match=rf"^override: behavior.steps=2500 has no effect: behavior.epochs=120 "
                                          rf"\({path}\) sizes the phase; set behavior.epochs=null to use steps$"):
        load_config(path, {"behavior.steps": 2500})
    with pytest.raises(ConfigError, match="behavior.steps=1000 has no effect"):   # the default value counts as set
        load_config(path, {"behavior.steps": 1000})
    c = load_config(path, {"behavior.steps": 2500, "behavior.epochs": None})
    assert (c.behavior.steps, c.behavior.epochs) == (2500, None)
    # an override's epochs supersede a file's steps: they size the phase, as they say
    c = load_config("test", {"behavior.epochs": 200})
    assert (c.behavior.steps, c.behavior.epochs) == (30, 200.0)


def test_a_file_setting_both_keys_is_refused_naming_the_file(tmp_path):
    path = _write(tmp_path, "critic: {steps: 1000, epochs: 100}\n")
    with pytest.raises(ConfigError, match=rf"^{path}: critic.steps=1000 has no effect: critic.epochs=100 \({path}\)"):
        load_config(path)
    with pytest.raises(ConfigError, match=rf"^{path}: behavior.condition_dropout=0.2 has no effect: "
                                          r"behavior.task_conditioned=false \(the default\)"):
        load_config(_write(tmp_path, "behavior: {condition_dropout: 0.2}\n"))
    # a value that asks for nothing (0 = off, null) is accepted beside what would override it
    load_config(_write(tmp_path, "behavior: {condition_dropout: 0.0}\ncritic: {pseudo_batch_size: null, "
                                 "distill_lambda: 0}\ndistributed: {lr_scaling: none}\n"))


def test_a_stored_config_is_a_record_and_a_dict_is_judged_on_its_changed_keys():
    moot = load_config("test", {"behavior.epochs": 5.0}).to_dict()
    moot["behavior"]["steps"] = 9       # as a checkpoint written before moot keys were refused may hold
    assert CuGROConfig.from_record(moot, "manifest.json config").behavior.steps == 9
    with pytest.raises(ConfigError, match=r"^manifest.json config: behavior.steps=9 has no effect"):
        CuGROConfig.from_dict(moot, "manifest.json config")
    record = CuGROConfig.from_record(moot, "manifest.json config")
    assert record.replace(**{"acting.steps": 3}).acting.steps == 3   # only the keys an override changes are judged
