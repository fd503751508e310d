"""Data-parallel training under torchrun: 2 CPU ranks (gloo, loopback) equal one process; failures, restarts.

The torchrun tests start `python -m torch.distributed.run --nproc_per_node 2` on 127.0.0.1 (gloo bound to
`lo`) at the `test` profile on two small MCAP datasets, and compare with a single-process run of the same
config and seed in this process: weights, logged losses and acting outputs agree within float tolerance.
"""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from cugro_ros.core.cugro.checkpoint import read_manifest, read_weights
from cugro_ros.core.cugro.config import ConfigError, DistributedConfig, load_config
from cugro_ros.core.cugro.datasets import load_sequence
from cugro_ros.core.cugro.distributed import (
    DistContext,
    DistributedError,
    batch_plan,
    check_batches,
    init_distributed,
)
from cugro_ros.core.cugro.learner import CuGROLearner
from cugro_ros.core.cugro.loops import IndexSampler
from cugro_ros.core.cugro.rollouts import scripted_dataset
from cugro_ros.core.data import write_dataset
from cugro_ros.core.diffusion.models import BehaviorModel
from cugro_ros.core.diffusion.samplers import sample
from cugro_ros.core.diffusion.schedule import VPSchedule
from cugro_ros.core.tasks import reference_tasks
from cugro_ros.runs.trainer import ContinualTrainer

torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]
WORKER = Path(__file__).with_name("dist_fault_worker.py")
WEIGHT_ATOL = 1e-4      # observed: ~1e-6 after 2 tasks (float summation order: DDP all-reduce, smaller matmuls)
LOSS_RTOL = 1e-5


# --------------------------------------------------------------------------------------------
# Pieces, in one process


def test_index_sampler_shards_partition_the_global_batch():
    whole = IndexSampler(50, 16, seed=3)
    shards = [IndexSampler(50, 8, seed=3, rank=r, world_size=2) for r in range(2)]
    for _ in range(10):   # crosses several epochs
        assert torch.equal(whole.next(), torch.cat([s.next() for s in shards]))


def test_loss_shards_average_to_the_global_batch_loss():
    torch.manual_seed(0)
    model = BehaviorModel(3, 2, {"widths": [16, 8], "embed_dim": 8, "fourier_features": 4}, VPSchedule())
    s, a = torch.rand(12, 3) * 2 - 1, torch.rand(12, 2) * 2 - 1
    full = model.loss(s, a, generator=torch.Generator().manual_seed(7))
    parts = [model.loss(s[r * 4:(r + 1) * 4], a[r * 4:(r + 1) * 4], generator=torch.Generator().manual_seed(7),
                        shard=(r, 3)) for r in range(3)]
    # each rank's mean over its rows; DDP averages over ranks -> the mean over the global batch
    assert torch.allclose(torch.stack(parts).mean(), full, rtol=1e-6)
    assert not torch.allclose(parts[0], parts[1])   # different rows, different noise
    # rank 0's shard of a 1-rank "world" is the plain loss (single-process runs are unchanged)
    again = model.loss(s, a, generator=torch.Generator().manual_seed(7), shard=(0, 1))
    assert torch.equal(again, full)


def test_sampling_with_given_noise_equals_drawing_it():
    torch.manual_seed(0)
    model = BehaviorModel(3, 2, {"widths": [16, 8], "embed_dim": 8, "fourier_features": 4}, VPSchedule())
    states = torch.rand(10, 3) * 2 - 1
    drawn = sample(model.net, model.schedule, states, 10, 2, "dpm_solver_3", 6, torch.Generator().manual_seed(5))
    noise = torch.randn(10, 2, generator=torch.Generator().manual_seed(5))
    # rows solved separately from their slice of the shared noise: the rows of the whole batch
    halves = [sample(model.net, model.schedule, states[sl], 5, 2, "dpm_solver_3", 6, noise=noise[sl])
              for sl in (slice(0, 5), slice(5, 10))]
    assert torch.allclose(torch.cat(halves), drawn, atol=1e-6)
    with pytest.raises(ValueError, match=r"noise must be \(10, 2\)"):
        sample(model.net, model.schedule, states, 10, 2, "dpm_solver_3", 6, noise=noise[:4])


def test_batch_plan_modes_and_lr_scaling():
    cfg = load_config("test").distributed
    assert batch_plan(64, 1e-3, cfg, 1) == batch_plan(64, 1e-3, cfg, 1)
    p = batch_plan(64, 1e-3, cfg, 4)
    assert (p.global_batch, p.per_rank, p.lr) == (64, 16, 1e-3)
    with pytest.raises(DistributedError, match=r"behavior.batch_size=64 .* divisible by the world size 3"):
        batch_plan(64, 1e-3, cfg, 3, "behavior.batch_size")
    per = load_config("test", {"distributed.batch_mode": "per_rank", "distributed.lr_scaling": "linear"}).distributed
    p = batch_plan(64, 1e-3, per, 4)
    assert (p.global_batch, p.per_rank) == (256, 64) and math.isclose(p.lr, 4e-3)
    sq = load_config("test", {"distributed.batch_mode": "per_rank", "distributed.lr_scaling": "sqrt"}).distributed
    assert math.isclose(batch_plan(64, 1e-3, sq, 4).lr, 2e-3)
    # in global mode the global batch does not change with the world size, so neither does the lr (a config
    # asking for it is refused: test_distributed_config_is_validated)
    lin = DistributedConfig(batch_mode="global", lr_scaling="linear")
    assert batch_plan(64, 1e-3, lin, 4).lr == 1e-3
    check_batches(load_config("test"), 2)
    with pytest.raises(DistributedError, match="critic.pseudo_batch_size=5"):
        check_batches(load_config("test", {"critic.pseudo_batch_size": 5}), 2)


def test_distributed_config_is_validated():
    with pytest.raises(ConfigError, match="distributed.batch_mode"):
        load_config("test", {"distributed.batch_mode": "mine"})
    with pytest.raises(ConfigError, match="distributed.lr_scaling"):
        load_config("test", {"distributed.lr_scaling": "cubic"})
    with pytest.raises(ConfigError, match=r"lr_scaling=linear has no effect: distributed.batch_mode=global"):
        load_config("test", {"distributed.lr_scaling": "linear"})
    with pytest.raises(ConfigError, match="distributed.timeout_s"):
        load_config("test", {"distributed.timeout_s": 0})


def test_plain_process_has_one_rank(monkeypatch):
    monkeypatch.delenv("WORLD_SIZE", raising=False)
    ctx = init_distributed(load_config("test"))
    assert (ctx.rank, ctx.world_size, ctx.active, ctx.is_main) == (0, 1, False, True)
    assert ctx.share(7) == slice(0, 7) and ctx.mean(2.5) == 2.5
    assert [DistContext(r, 3).share(7) for r in range(3)] == [slice(0, 3), slice(3, 5), slice(5, 7)]


def test_world_size_without_torchrun_is_a_clear_error(monkeypatch, tmp_path, capsys):
    from cugro_ros.cli import main

    monkeypatch.setenv("WORLD_SIZE", "2")
    for name in ("RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT"):
        monkeypatch.delenv(name, raising=False)
    rc = main(["train", str(tmp_path / "missing.mcap"), "--config", "test", "--out", str(tmp_path / "run")])
    assert rc == 2
    assert "WORLD_SIZE=2 but RANK, LOCAL_RANK, MASTER_ADDR, MASTER_PORT not set" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# torchrun, 2 CPU ranks


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("dist_data")
    paths = []
    for i, spec in enumerate(reference_tasks("halfcheetah_vel", 2)):
        paths.append(write_dataset(root / f"task{i}.mcap", scripted_dataset(spec, 300, seed=i)))
    return [str(p) for p in paths]


@pytest.fixture(scope="module")
def reference(files, tmp_path_factory):
    """One process, the same config and seed: what every torchrun run below must reproduce."""
    out = tmp_path_factory.mktemp("dist_ref")
    ContinualTrainer(load_config("test"), "cugro", out).run(load_sequence(files))
    return out


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(program: list[str], max_restarts: int = 0, timeout: float = 120) -> subprocess.CompletedProcess:
    env = dict(os.environ, MASTER_ADDR="127.0.0.1", GLOO_SOCKET_IFNAME="lo", OMP_NUM_THREADS="1",
               PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")]))
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_PORT", "TORCHELASTIC_RESTART_COUNT"):
        env.pop(name, None)
    # The c10d rendezvous, as a multi-node job uses it, on loopback.
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "--rdzv-backend", "c10d",
           "--rdzv-endpoint", f"127.0.0.1:{_free_port()}", "--rdzv-id", "test", "--local-addr", "127.0.0.1",
           "--max-restarts", str(max_restarts), *program]
    return subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True, timeout=timeout)


def _assert_same_run(ref: Path, run: Path) -> None:
    for task in ("task_00", "task_01"):
        m_ref, m_run = read_manifest(ref / task), read_manifest(run / task)
        for name in ("behavior", "state", "critic"):
            a, b = read_weights(ref / task, m_ref, name), read_weights(run / task, m_run, name)
            for key in a:
                assert torch.allclose(a[key], b[key], atol=WEIGHT_ATOL, rtol=0), \
                    f"{task}/{name}.{key}: max diff {float((a[key] - b[key]).abs().max()):.2e}"
        for h_ref, h_run in zip(m_ref["history"], m_run["history"], strict=True):
            for phase in ("state", "behavior", "critic"):
                fit_ref, fit_run = h_ref["phases"][phase][f"{phase}_fit"], h_run["phases"][phase][f"{phase}_fit"]
                assert fit_run["steps"] == fit_ref["steps"] and fit_run["samples"] == fit_ref["samples"]
                np.testing.assert_allclose(fit_run["losses"], fit_ref["losses"], rtol=LOSS_RTOL)
        if task == "task_01":   # the pseudo data was generated across the ranks: as many samples
            assert m_run["history"][1]["phases"]["replay"]["pseudo_samples"] == \
                m_ref["history"][1]["phases"]["replay"]["pseudo_samples"] > 0
    # evaluation outputs: the trained policies act alike (same seeded candidates, same Q arg-max)
    a, _ = CuGROLearner.from_checkpoint(ref / "task_01", load_state_model=False)
    b, _ = CuGROLearner.from_checkpoint(run / "task_01", load_state_model=False)
    obs = np.stack([r.state_norm.denormalize(np.linspace(-0.9, 0.9, 8)[:, None] * np.ones(r.state_norm.low.shape))
                    for r in a.records])
    for task in (0, 1):
        act_a = a.act_batch(obs[task], task, deterministic=True, generator=torch.Generator().manual_seed(0))
        act_b = b.act_batch(obs[task], task, deterministic=True, generator=torch.Generator().manual_seed(0))
        np.testing.assert_allclose(act_b, act_a, atol=1e-4)


def test_two_ranks_equal_one_process(files, reference, tmp_path):
    out = tmp_path / "ddp"
    proc = _torchrun(["-m", "cugro_ros.cli", "train", *files, "--config", "test", "--out", str(out)])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "data-parallel over 2 ranks (gloo)" in proc.stderr
    # rank 0 alone logs and prints: one phase line per phase, one path per task
    assert proc.stderr.count("[cugro task 1] critic ") == 1
    assert proc.stdout.split() == [str(out / "task_00"), str(out / "task_01")]
    # rank 0 alone also writes the TensorBoard files and the loss curves
    assert sorted(p.name for p in out.iterdir()) == ["losses.png", "task_00", "task_01", "tensorboard"]
    _assert_same_run(reference, out)


def test_failed_rank_fails_the_job_with_its_error(files, tmp_path):
    out = tmp_path / "ddp"
    start = time.monotonic()
    proc = _torchrun([str(WORKER), "raise", *files, "--config", "test", "--out", str(out), "--quiet"])
    elapsed = time.monotonic() - start
    assert proc.returncode != 0
    err = proc.stderr
    # torchrun's summary names the failing rank and its error as the root cause
    root = err[err.index("Root Cause"):]
    assert "rank      : 1" in root and "RuntimeError: injected fault on rank 1 in task 1" in root
    assert "cugro train (rank 0/2): failed" in err     # the surviving rank says why it stopped too
    # rank 0, waiting in a collective, was stopped at once (not after distributed.timeout_s = 1800 s)
    assert elapsed < 90
    # what was finished stays: task 0 and the phase checkpoint of task 1 (replay, state)
    assert sorted(p.name for p in out.iterdir() if p.name not in ("tensorboard", "losses.png")) == [
        "task_00", "task_01.partial"]
    assert read_manifest(out / "task_01.partial")["progress"]["phases_done"] == ["replay", "state"]


def test_hung_rank_times_out_the_collectives(files, tmp_path):
    out = tmp_path / "ddp"
    proc = _torchrun([str(WORKER), "hang", *files, "--config", "test", "--out", str(out), "--quiet",
                      "--set", "distributed.timeout_s=3"])
    assert proc.returncode != 0
    root = proc.stderr[proc.stderr.index("Root Cause"):]
    assert "rank      : 0" in root and "Timed out" in root
    assert "distributed.timeout_s=3 s" in proc.stderr


def test_restarted_job_resumes_and_per_rank_batches_equal_the_global_batch(files, reference, tmp_path):
    """Rank 1 crashes in task 1 on the first attempt; torchrun restarts the job, which resumes from the phase
    checkpoint. Batches of 32 per rank on 2 ranks (`per_rank`) are the global batch of 64 of the reference."""
    out = tmp_path / "ddp"
    per_rank = ["--set", "distributed.batch_mode=per_rank", "--set", "behavior.batch_size=32",
                "--set", "state.batch_size=32", "--set", "critic.batch_size=32"]
    proc = _torchrun([str(WORKER), "raise-once", *files, "--config", "test", "--out", str(out), *per_rank],
                     max_restarts=1)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "injected fault on rank 1" in proc.stderr
    assert f"resuming task 1 after phase(s) replay, state from {out / 'task_01.partial'}" in proc.stderr
    _assert_same_run(reference, out)
