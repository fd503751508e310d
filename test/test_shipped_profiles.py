"""Every shipped profile (config/learner_*, collect_*, pipeline_*.yaml) loads as its users build it, with no key
that another key overrides, and the pipeline profiles' learner budgets are the ones their descriptions state."""

from __future__ import annotations

from pathlib import Path

import pytest

from cugro_ros.core.cugro.config import load_config
from cugro_ros.core.cugro.loops import steps_for
from cugro_ros.core.cugro.methods import get_method
from cugro_ros.core.parameter_spec import values_from
from cugro_ros.runs import learner_setup, lockstep_collection
from cugro_ros.runs.collect import load_profile as load_collect_profile
from cugro_ros.runs.pipeline_profile import learner_config
from cugro_ros.runs.pipeline_profile import load_profile as load_pipeline_profile

CONFIG = Path(__file__).resolve().parents[1] / "config"


def _shipped(kind: str) -> list[Path]:
    paths = sorted(CONFIG.glob(f"{kind}_*.yaml"))
    assert paths, f"no config/{kind}_*.yaml"
    return paths


@pytest.mark.parametrize("path", _shipped("learner"), ids=lambda p: p.stem)
def test_every_learner_profile_loads(path):
    assert load_config(path).profile == path.stem.removeprefix("learner_")


@pytest.mark.parametrize("path", _shipped("collect"), ids=lambda p: p.stem)
def test_every_collection_profile_loads(path):
    config = load_collect_profile(path)
    assert config.warmup_steps <= config.steps


@pytest.mark.parametrize("path", _shipped("pipeline"), ids=lambda p: p.stem)
def test_every_pipeline_profile_loads_with_its_learner_and_collector_settings(path, tmp_path):
    profile = load_pipeline_profile(path)
    learner = {**profile.params("learner"), "checkpoint_dir": str(tmp_path)}
    # as the learner node builds it (its config profile, its overrides on top, its method's settings) and as
    # `cugro pipeline` checks it before any node starts
    setup = learner_setup.check_params(values_from(learner_setup.LearnerParams, learner, path.name))
    assert setup["config"] == get_method(setup["method"]).configure(learner_config(profile))
    collector = values_from(lockstep_collection.CollectorParams, profile.params("collector"), path.name)
    config = lockstep_collection.check_params(collector)      # as the collector node resolves it
    assert config.warmup_steps <= config.steps


@pytest.mark.parametrize(("name", "budget", "warm"),
                         [("default", (2813, 2000, 2000), 1000), ("quick", (600, 500, 800), 400)])
def test_the_pipeline_budgets_are_the_steps_in_effect(name, budget, warm):
    """docs/pipeline.md's behavior/state/critic steps on task 2's 15k rows (real + pseudo), and the warm
    critic's: `default` sizes the behaviour model in the `cpu` profile's epochs (48 of the union), `quick`
    in steps (epochs null, so its steps count whatever the rows)."""
    c = learner_config(load_pipeline_profile(CONFIG / f"pipeline_{name}.yaml"))
    phases = (c.behavior, c.state, c.critic)
    assert c.critic.warm_steps == warm
    assert tuple(steps_for(p.steps, p.epochs, 15_000, p.batch_size) for p in phases) == budget
