"""SfBC selection: argmax in deterministic mode, top-k average at large alpha, sampling law at finite alpha."""

import pytest
import torch

from cugro_ros.core.acting import choose, select_action, select_actions
from cugro_ros.core.diffusion.models import BehaviorModel

torch.set_num_threads(1)


class FakeBehavior:
    """Returns fixed candidates: candidate m of state i is (m + 100 i, -m) in every dimension pair."""

    state_dim = 3

    def __init__(self):
        self.calls = []

    def sample(self, states, steps, solver, generator, num_per_state, task_ids=None):
        self.calls.append((states.shape[0], num_per_state, steps, solver))
        self.task_ids = task_ids
        b = states.shape[0]
        m = torch.arange(num_per_state, dtype=torch.float32)
        cand = torch.stack([m[None].expand(b, -1) + 100 * torch.arange(b)[:, None], -m[None].expand(b, -1)], dim=-1)
        return cand.reshape(b * num_per_state, 2)


def q_prefers(order):
    """Q(s, a) ranks candidates by `order` (a permutation of candidate indices, best first)."""
    rank = {m: len(order) - i for i, m in enumerate(order)}  # unranked candidates get 0

    def q_fn(states, actions):
        idx = (actions[:, 0] % 100).long()
        return torch.tensor([float(rank.get(int(i), 0)) for i in idx])

    return q_fn


def test_one_batched_sampling_pass_and_deterministic_argmax():
    fb = FakeBehavior()
    a = select_action(fb, q_prefers([7, 3, 1, 0]), torch.zeros(3), num_candidates=8, deterministic=True, steps=5,
                      solver="ddim")
    assert a.tolist() == [7.0, -7.0]
    assert fb.calls == [(1, 8, 5, "ddim")]  # one call for all candidates


def test_large_alpha_averages_the_top_k():
    fb = FakeBehavior()
    q = q_prefers([7, 3, 1, 0, 2, 4, 5, 6])
    g = torch.Generator().manual_seed(0)
    for _ in range(20):
        a = select_action(fb, q, torch.zeros(3), num_candidates=8, alpha=1e4, num_selected=4, generator=g)
        assert a.tolist() == [pytest.approx((7 + 3 + 1 + 0) / 4), pytest.approx(-(7 + 3 + 1 + 0) / 4)]
    a = select_action(fb, q, torch.zeros(3), num_candidates=8, num_selected=8, generator=g)  # all, without replacement
    assert a[0].item() == pytest.approx(3.5)


def test_selection_law_is_softmax_without_replacement():
    q = torch.tensor([[0.0, 0.01, 0.02, 0.03]])  # alpha 100 -> logits 0, 1, 2, 3
    cand = torch.eye(4)[None]                     # candidate m = unit vector m
    p = torch.softmax(100 * q[0], 0)
    g = torch.Generator().manual_seed(0)
    n = 20000
    counts = torch.zeros(4)
    for _ in range(n // 500):
        counts += choose(q.expand(500, -1), cand.expand(500, -1, -1), alpha=100.0, num_selected=1, generator=g).sum(0)
    assert torch.allclose(counts / n, p, atol=0.015)
    # two without replacement: first pick ~ p, the pair never repeats -> each row has exactly two 0.5 entries
    pair = choose(q.expand(1000, -1), cand.expand(1000, -1, -1), alpha=100.0, num_selected=2, generator=g)
    assert torch.all((pair == 0.5).sum(1) == 2)
    # P(candidate 3 in the pair) = p3 + sum_{j != 3} p_j p3 / (1 - p_j)
    p3 = float(p[3] + sum(p[j] * p[3] / (1 - p[j]) for j in range(3)))
    assert float((pair[:, 3] > 0).float().mean()) == pytest.approx(p3, abs=0.04)


def test_batched_states_pick_per_state():
    fb = FakeBehavior()
    q = q_prefers([5, 2, 0, 1, 3, 4])
    out = select_actions(fb, q, torch.zeros(4, 3), num_candidates=6, deterministic=True)
    assert out[:, 0].tolist() == [5.0, 105.0, 205.0, 305.0]
    assert fb.calls == [(4, 6, 15, "dpmpp_2m")]


def test_q_sees_each_state_with_its_candidates():
    fb = FakeBehavior()
    seen = {}

    def q_fn(states, actions):
        seen["s"], seen["a"] = states.clone(), actions.clone()
        return torch.zeros(len(actions))

    states = torch.arange(6, dtype=torch.float32).reshape(2, 3)
    select_actions(fb, q_fn, states, num_candidates=4, deterministic=True)
    assert torch.equal(seen["s"], states.repeat_interleave(4, 0))
    assert torch.equal(seen["a"][:4, 0], torch.arange(4.0)) and torch.equal(seen["a"][4:, 0], 100 + torch.arange(4.0))


def test_real_behavior_model_is_seeded_and_bad_arguments_rejected():
    torch.manual_seed(0)
    bm = BehaviorModel(3, 2, {"widths": (16, 8), "embed_dim": 8})
    q = lambda s, a: -(a**2).sum(1)
    s = torch.randn(3)
    a1 = select_action(bm, q, s, steps=4, generator=torch.Generator().manual_seed(3))
    a2 = select_action(bm, q, s, steps=4, generator=torch.Generator().manual_seed(3))
    assert a1.shape == (2,) and torch.equal(a1, a2) and a1.abs().max() <= 1
    with pytest.raises(ValueError, match="num_selected"):
        select_action(bm, q, s, num_candidates=4, num_selected=5)
    with pytest.raises(ValueError, match="1-D"):
        select_action(bm, q, torch.randn(2, 3))
    with pytest.raises(ValueError, match=r"\(B, 3\)"):
        select_actions(bm, q, torch.randn(2, 4))
