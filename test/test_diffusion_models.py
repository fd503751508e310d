"""BehaviorModel / StateModel: shapes, conditions, determinism, and that they learn a simple target."""

import pytest
import torch

from cugro_ros.core.diffusion.models import BehaviorModel, StateModel

torch.set_num_threads(1)
SMALL = {"widths": (32, 16), "embed_dim": 16}


def test_behavior_model_loss_and_sample_shapes():
    torch.manual_seed(0)
    bm = BehaviorModel(5, 2, SMALL)
    loss = bm.loss(torch.randn(32, 5), torch.rand(32, 2) * 2 - 1)
    assert loss.ndim == 0 and loss.requires_grad
    a = bm.sample(torch.randn(3, 5), steps=4, generator=torch.Generator().manual_seed(0), num_per_state=7)
    assert a.shape == (21, 2) and a.abs().max() <= 1.0 and not a.requires_grad
    assert bm.sample(torch.randn(5), steps=3, solver="dpm_solver_3").shape == (1, 2)
    with pytest.raises(ValueError, match=r"states must be \(N, 5\)"):
        bm.loss(torch.randn(4, 6), torch.randn(4, 2))
    with pytest.raises(ValueError, match="4 states but 3 actions"):
        bm.loss(torch.randn(4, 5), torch.randn(3, 2))


def test_behavior_candidates_are_grouped_by_state():
    torch.manual_seed(0)
    bm = BehaviorModel(3, 2, SMALL)
    states = torch.randn(2, 3)
    g = torch.Generator().manual_seed(4)
    both = bm.sample(states, steps=5, generator=g, num_per_state=6)
    # rows 0..5 belong to state 0: same noise + same state -> identical to sampling that block alone
    g = torch.Generator().manual_seed(4)
    noise = torch.randn(12, 2, generator=g)
    from cugro_ros.core.diffusion.samplers import get_solver
    with torch.no_grad():
        eps_fn = bm.net.bind_condition(states[:1])
        alone = get_solver("dpmpp_2m").solve(eps_fn, noise[:6], bm.schedule, 5).clamp(-1, 1)
    assert torch.allclose(both[:6], alone, atol=1e-6)


def test_task_conditioned_behavior_model_sees_the_task():
    torch.manual_seed(0)
    bm = BehaviorModel(5, 2, SMALL, num_task_slots=4)
    assert bm.task_conditioned and bm.net.cond_dim == 5 + 4
    s = torch.randn(3, 5)
    cond = bm.condition(s, torch.tensor([0, 2, 3]))
    assert torch.equal(cond[:, :5], s) and cond[:, 5:].tolist() == [[1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
    assert bm.condition(s, 1)[:, 5:].tolist() == [[0, 1, 0, 0]] * 3       # one int: every row
    assert bm.loss(s, torch.rand(3, 2), torch.tensor([0, 2, 3])).ndim == 0
    # the task changes the samples: same state, same noise, another task
    a0 = bm.sample(s, steps=4, generator=torch.Generator().manual_seed(0), num_per_state=5, task_ids=0, clip=False)
    a1 = bm.sample(s, steps=4, generator=torch.Generator().manual_seed(0), num_per_state=5, task_ids=1, clip=False)
    assert a0.shape == (15, 2) and not torch.allclose(a0, a1)
    with pytest.raises(ValueError, match="task-conditioned.*pass task_ids"):
        bm.sample(s, steps=2)
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        bm.loss(s, torch.rand(3, 2), torch.tensor([0, 1, 4]))
    with pytest.raises(ValueError, match="3 rows but 2 task ids"):
        bm.loss(s, torch.rand(3, 2), torch.tensor([0, 1]))
    with pytest.raises(ValueError, match="not task-conditioned"):
        BehaviorModel(5, 2, SMALL).sample(s, steps=2, task_ids=0)


def test_state_model_conditions_and_errors():
    torch.manual_seed(0)
    sm = StateModel(4, num_task_slots=5, net_config=SMALL)
    cond = sm.task_condition(torch.tensor([0, 3, 4]))
    assert cond.tolist() == [[1, 0, 0, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]]
    assert sm.loss(torch.randn(3, 4), torch.tensor([0, 3, 4])).ndim == 0
    x = sm.sample(2, 50, steps=6, generator=torch.Generator().manual_seed(1))
    assert x.shape == (50, 4) and x.abs().max() <= 1.0
    with pytest.raises(ValueError, match=r"\[0, 5\)"):
        sm.sample(5, 10, steps=3)
    with pytest.raises(ValueError, match="2 task ids"):
        sm.loss(torch.randn(3, 4), torch.tensor([0, 1]))


def test_seeded_sampling_is_deterministic():
    torch.manual_seed(0)
    sm = StateModel(3, 2, SMALL)
    a = sm.sample(1, 20, steps=9, solver="dpm_solver_3", generator=torch.Generator().manual_seed(5))
    b = sm.sample(1, 20, steps=9, solver="dpm_solver_3", generator=torch.Generator().manual_seed(5))
    assert torch.equal(a, b)


def test_state_model_learns_two_task_conditional_distribution():
    # task 0: states around -0.5, task 1: around +0.5 (1-D): a few hundred steps must separate them
    torch.manual_seed(0)
    sm = StateModel(1, 3, {"widths": (64, 32), "embed_dim": 32})
    opt = torch.optim.Adam(sm.parameters(), lr=3e-3)
    g = torch.Generator().manual_seed(0)
    for _ in range(400):
        ids = torch.randint(0, 2, (256,), generator=g)
        x = (ids.float() - 0.5)[:, None] + 0.1 * torch.randn(256, 1, generator=g)
        loss = sm.loss(x, ids, generator=g)
        opt.zero_grad()
        loss.backward()
        opt.step()
    s0 = sm.sample(0, 500, steps=15, generator=torch.Generator().manual_seed(1))
    s1 = sm.sample(1, 500, steps=15, generator=torch.Generator().manual_seed(1))
    assert float(s0.mean()) == pytest.approx(-0.5, abs=0.1) and float(s1.mean()) == pytest.approx(0.5, abs=0.1)
    assert float(s0.std()) < 0.25 and float(s1.std()) < 0.25
