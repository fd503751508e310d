"""`precision.*`: fp32, bf16 autocast (fp32 master weights, fp32 losses and ODE state) or auto, per phase;
a checkpoint records what each phase computed in and loads at any precision."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cugro_ros.core import precision as precision_mod
from cugro_ros.core.cugro.checkpoint import read_manifest, read_weights
from cugro_ros.core.cugro.config import ConfigError, load_config
from cugro_ros.core.cugro.policy import CuGROPolicy
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.precision import PrecisionError, check_precision, compute_precision, resolve_precision
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.runs.trainer import ContinualTrainer

PHASES = ("state", "behavior", "critic", "generation", "relabel", "acting")
TINY = {"behavior.steps": 20, "state.steps": 20, "critic.steps": 20}


def _all(precision: str) -> dict[str, str]:
    return {f"precision.{p}": precision for p in PHASES}


def test_the_config_takes_fp32_bf16_auto_and_refuses_others():
    assert load_config("test", _all("auto")).precision.behavior == "auto"
    with pytest.raises(ConfigError, match=r"precision\.critic' must be one of \['fp32', 'bf16', 'auto'\]"):
        load_config("test", {"precision.critic": "fp16"})


def test_bf16_runs_the_layers_in_bf16_and_leaves_the_loss_in_fp32():
    layer = torch.nn.Linear(8, 4)
    x, target = torch.randn(16, 8), torch.randn(16, 4)
    with compute_precision("fp32", "cpu"):
        assert layer(x).dtype == torch.float32
    with compute_precision("bf16", "cpu"):
        out = layer(x)
        loss = ((out - target) ** 2).mean()      # as noise_prediction_loss: bf16 output minus fp32 target
    assert out.dtype == torch.bfloat16 and loss.dtype == torch.float32
    loss.backward()
    assert layer.weight.grad.dtype == torch.float32   # fp32 master weights


def test_auto_resolves_by_the_hardware(monkeypatch):
    monkeypatch.setattr(precision_mod, "native_bf16", lambda device: False)
    assert resolve_precision("auto", "cpu") == "fp32"
    monkeypatch.setattr(precision_mod, "native_bf16", lambda device: True)
    assert resolve_precision("auto", "cpu") == "bf16" and resolve_precision("fp32", "cpu") == "fp32"


def test_bf16_on_a_gpu_without_it_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: False)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda *a, **k: "Old GPU")
    with pytest.raises(PrecisionError, match="precision.behavior: bf16 asked for, but Old GPU does not support it"):
        check_precision("bf16", "cuda", "precision.behavior")
    check_precision("fp32", "cuda")


@pytest.fixture(scope="module")
def datasets():
    return [scripted_dataset(spec, 120, seed=spec.index) for spec in reference_tasks("halfcheetah_vel", 2, horizon=30)]


def test_bf16_training_follows_fp32_and_its_checkpoint_is_fp32_weights(datasets, tmp_path):
    torch.set_num_threads(1)
    losses, paths = {}, {}
    for name in ("fp32", "bf16"):
        paths[name] = ContinualTrainer(load_config("test", {**TINY, **_all(name)}), "cugro", tmp_path / name,
                                       final=False).run(datasets)[-1]
        history = read_manifest(paths[name])["history"]
        losses[name] = [h["phases"][p][f"{p}_fit"]["final_loss"] for h in history for p in ("state", "behavior")]
    # Same seeds, same data: bf16 rounding moves the losses a little, not the training.
    np.testing.assert_allclose(losses["bf16"], losses["fp32"], rtol=0.1)
    manifest = read_manifest(paths["bf16"])
    assert manifest["precision"] == dict.fromkeys(PHASES, "bf16")
    assert all(t.dtype == torch.float32 for t in read_weights(paths["bf16"], manifest, "behavior").values())
    # It acts at fp32 (the policy's config as trained, acting overridden) and at bf16, finitely and in bounds.
    obs = datasets[0].obs[:3]
    for acting in ("fp32", "bf16"):
        policy = CuGROPolicy.from_checkpoint(paths["bf16"], seed=1)
        policy.learner.config.precision.acting = acting
        actions = policy.act_batch(obs, 0)
        assert actions.shape == (3, 6) and np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1.0)
