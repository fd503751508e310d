"""The Generative Actor Critic (seed 001): its pieces against known answers, and collection with it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from cugro_ros.cli import main as cugro_main
from cugro_ros.core.agents import make_agent
from cugro_ros.core.agents.quantile import IQNActor, huber_quantile_loss
from cugro_ros.core.agents.replay import Batch
from cugro_ros.core.gac.agent import GAC, AIQNActor, GACConfig, positive_advantage


def test_quantile_regression_of_a_known_distribution_recovers_its_quantiles():
    torch.manual_seed(0)
    actor = IQNActor(1, 1, (32, 32), 16)
    opt = torch.optim.Adam(actor.parameters(), lr=3e-3)
    obs = torch.zeros(128, 1)
    for _ in range(800):
        target = 2 * torch.rand(128, 1) ** 2 - 1       # a skewed distribution on [-1, 1]: Q(tau) = 2 tau^2 - 1
        tau = torch.rand(128, 1)
        loss = huber_quantile_loss(target[None, :, :], actor(obs, tau)[:, None, :], tau[:, None, :], 0.05).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        for q in (0.1, 0.5, 0.9):
            true = 2 * q ** 2 - 1
            got = float(actor(torch.zeros(1, 1), torch.tensor([[q]])))
            assert got == pytest.approx(true, abs=0.05), (q, got, true)


def test_the_advantage_filter_keeps_exactly_the_positive_advantage_candidates():
    q = torch.tensor([[1.0, 2.0, 3.0], [0.0, -1.0, 5.0]])
    v = torch.tensor([[2.0], [0.0]])
    assert positive_advantage(q, v).tolist() == [[False, False, True], [False, False, True]]


def test_the_huber_quantile_loss_is_eqs_4_and_5():
    target, pred, tau = torch.tensor([1.0, -1.0, 0.05]), torch.zeros(3), torch.tensor([0.9, 0.9, 0.5])
    kappa = 0.1
    expected = torch.tensor([0.9 * kappa * (1.0 - kappa / 2), 0.1 * kappa * (1.0 - kappa / 2), 0.5 * 0.05 ** 2 / 2])
    torch.testing.assert_close(huber_quantile_loss(target, pred, tau, kappa), expected / kappa)


def test_the_aiqn_actor_is_autoregressive():
    actor = AIQNActor(3, 2, (32, 32), 8)
    obs = torch.randn(1, 3)
    a = actor(obs, torch.tensor([[0.2, 0.5]]))
    b = actor(obs, torch.tensor([[0.2, 0.9]]))                  # only tau_1 changed: dimension 0 is the same
    c = actor(obs, torch.tensor([[0.8, 0.5]]))                  # tau_0 changed: both dimensions move
    assert a[0, 0] == b[0, 0] and a[0, 1] != b[0, 1]
    assert a[0, 0] != c[0, 0] and a[0, 1] != c[0, 1]


@pytest.mark.parametrize("actor", ["iqn", "aiqn"])
def test_a_gac_update_trains_every_network_and_moves_the_targets_softly(actor):
    agent = GAC(3, 2, [-2.0, -1.0], [2.0, 1.0], GACConfig(actor=actor, hidden=(32, 32), batch_size=16,
                                                            value_samples=4, candidates=4, quantile_samples=4), seed=0)
    g = torch.Generator().manual_seed(0)
    batch = Batch(torch.randn(16, 3, generator=g), torch.rand(16, 2, generator=g) * 2 - 1,
                  torch.randn(16, 1, generator=g), torch.randn(16, 3, generator=g), torch.zeros(16, 1))
    before = {n: [p.detach().clone() for p in getattr(agent, n).parameters()]
              for n in ("actor", "value", "qf1", "value_target")}
    info = agent.update(batch)
    for name, params in before.items():
        assert not all(torch.equal(a, b) for a, b in zip(params, getattr(agent, name).parameters(), strict=True)), name
    assert 0.0 <= info["kept"] <= 1.0 and np.isfinite(info["q_loss"])
    action = agent.act(np.zeros(3))
    assert np.all((action >= [-2.0, -1.0]) & (action <= [2.0, 1.0]))
    np.testing.assert_array_equal(agent.act(np.zeros(3), deterministic=True), agent.act(np.zeros(3), True))


def test_collect_with_gac(tmp_path):
    out = tmp_path / "gac"
    assert cugro_main(["collect", "--family", "halfcheetah_vel", "--tasks", "1", "--profile", "test", "--agent", "gac",
                       "--out", str(out)]) == 0
    from cugro_ros.core.data import read_dataset

    ds = read_dataset(sorted(out.glob("*.mcap")))
    assert len(ds) == 400 and np.all(np.isfinite(ds.actions)) and np.abs(ds.actions).max() <= 1.0


def test_bad_gac_settings_are_refused():
    with pytest.raises(ValueError, match="actor must be one of"):
        make_agent("gac", 3, 1, [-1.0], [1.0], GACConfig(actor="gan"))


def _benchmark_args(out, env: str, agents: str, steps: int, eval_every: int) -> list[str]:
    return ["agent-benchmark", "--env", env, "--agents", agents, "--seeds", "0", "--steps", str(steps),
            "--warmup", str(steps // 2), "--eval-every", str(eval_every), "--eval-episodes", "1", "--profile", "test",
            "--out", str(out)]


def test_the_agent_benchmark_writes_curves_and_resumes(tmp_path, capsys):
    out = tmp_path / "bench"
    args = _benchmark_args(out, "Pendulum-v1", "gac_aiqn,td3", steps=60, eval_every=30)
    assert cugro_main(args) == 0
    doc = json.loads((out / "benchmark.json").read_text())
    assert doc["agents"]["gac_aiqn"]["steps"] == [30, 60] and len(doc["runs"]["td3"]) == 1
    assert (out / "curves.png").stat().st_size > 0
    capsys.readouterr()
    assert cugro_main(args) == 0
    assert "training" not in capsys.readouterr().out                 # both runs were done: nothing retrained
    # Another evaluation schedule is another experiment: those runs are trained again, not relabelled.
    other = [*args]
    other[other.index("--eval-every") + 1] = "60"
    assert cugro_main(other) == 0
    assert capsys.readouterr().out.count("training 60 steps") == 2
    assert json.loads((out / "benchmark.json").read_text())["agents"]["td3"]["steps"] == [60]
    assert cugro_main([*args[:4], "gan", *args[5:]]) == 2


@pytest.mark.parametrize("env, message", [("NoSuchEnv-v0", "doesn't exist"),
                                          ("Pendulum-v99", "version"),
                                          ("CartPole-v1", "need a Box (continuous) action space")])
def test_the_agent_benchmark_refuses_an_env_it_cannot_run_with_a_message(tmp_path, capsys, env, message):
    out = tmp_path / "bench"
    assert cugro_main(_benchmark_args(out, env, "td3", steps=20, eval_every=20)) == 2   # was a gymnasium traceback
    err = capsys.readouterr().err
    assert err.startswith(f"cugro agent-benchmark: --env '{env}': ") and message in err, err
    assert not out.exists()


def test_the_agent_benchmark_runs_on_a_task_of_the_suite(tmp_path, capsys):
    out = tmp_path / "suite"
    args = _benchmark_args(out, "halfcheetah_vel:1", "td3", steps=40, eval_every=40)
    assert cugro_main(args) == 0
    doc = json.loads((out / "benchmark.json").read_text())
    assert doc["env"] == "halfcheetah_vel:1" and doc["agents"]["td3"]["steps"] == [40]
    assert cugro_main([*args[:2], "halfcheetah_vel:7", *args[3:]]) == 2
    assert "reference tasks 0..4" in capsys.readouterr().err
    # A hyperparameter on top of the profile's is stored with the run; a bad one fails before training.
    assert cugro_main([*args, "--agents", "gac_iqn", "--set", "gac.exploration=ou"]) == 0
    run = json.loads((out / "runs" / "gac_iqn_seed0.json").read_text())
    assert run["hyperparameters"]["exploration"] == "ou"
    capsys.readouterr()
    for bad in ("gac.bogus=1", "ppo.lr=1", "gac.exploration=brownian"):
        assert cugro_main([*args, "--set", bad]) == 2
        assert "training" not in capsys.readouterr().out
