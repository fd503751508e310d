"""Dense U-Net: shapes, gradients, the bound-condition fast path, the time cache, configs."""

import pytest
import torch

from cugro_ros.core.diffusion.networks import DenseUNet, DenseUNetConfig

torch.set_num_threads(1)


def make(widths=(32, 16, 8), data_dim=3, cond_dim=5, seed=0):
    torch.manual_seed(seed)
    return DenseUNet(data_dim, cond_dim, widths, embed_dim=16)


def test_output_shape_and_skip_layout():
    net = make()
    x, t, c = torch.randn(7, 3), torch.rand(7), torch.randn(7, 5)
    assert net(x, t, c).shape == (7, 3)
    # up path widths mirror the down path; output Linear takes [d_1, u_1]
    assert [b.out_dim for b in net.down] == [32, 16, 8]
    assert [b.in_dim for b in net.up] == [16, 32] and net.out.in_features == 64
    ref = DenseUNet(6, 17)  # paper widths: 512 -> 256 -> 128, middle 128, up 256 -> 512
    assert [b.out_dim for b in ref.down] == [512, 256, 128]
    assert [b.out_dim for b in ref.up] == [256, 512] and ref.out.in_features == 1024


def test_gradients_reach_every_trainable_parameter():
    net = make()
    x, t, c = torch.randn(16, 3), torch.rand(16), torch.randn(16, 5)
    net(x, t, c).pow(2).sum().backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
    # the Fourier features are fixed: a buffer, saved with the weights, never trained
    assert "time_embed.0.W" in net.state_dict() and "time_embed.0.W" not in dict(net.named_parameters())


def test_output_depends_on_time_and_condition():
    net = make()
    x, c = torch.randn(4, 3), torch.randn(4, 5)
    assert not torch.allclose(net(x, torch.full((4,), 0.1), c), net(x, torch.full((4,), 0.9), c))
    assert not torch.allclose(net(x, torch.full((4,), 0.5), c), net(x, torch.full((4,), 0.5), c + 1.0))


def test_bound_condition_equals_forward_with_broadcast_and_repeat():
    net = make()
    x = torch.randn(6, 3)
    with torch.no_grad():
        c1 = torch.randn(1, 5)
        eps = net.bind_condition(c1)(x, 0.3)
        assert torch.allclose(eps, net(x, torch.full((6,), 0.3), c1.expand(6, -1)), atol=1e-6)
        c2 = torch.randn(2, 5)  # two conditions x three samples each
        eps = net.bind_condition(c2, repeat=3)(x, 0.7)
        assert torch.allclose(eps, net(x, torch.full((6,), 0.7), c2.repeat_interleave(3, 0)), atol=1e-6)


def test_time_cache_is_invalidated_by_training_and_loading():
    net = make()
    x, c = torch.randn(5, 3), torch.randn(1, 5)
    with torch.no_grad():
        before = net.bind_condition(c)(x, 0.4).clone()
        assert 0.4 in net._time_cache
    opt = torch.optim.SGD(net.parameters(), lr=0.5)
    net(x, torch.rand(5), c.expand(5, -1)).sum().backward()
    opt.step()
    with torch.no_grad():
        after = net.bind_condition(c)(x, 0.4)
        fresh = net(x, torch.full((5,), 0.4), c.expand(5, -1))
    assert not torch.allclose(before, after) and torch.allclose(after, fresh, atol=1e-6)
    other = make(seed=1)
    net.load_state_dict(other.state_dict())
    with torch.no_grad():
        assert torch.allclose(net.bind_condition(c)(x, 0.4), other.bind_condition(c)(x, 0.4), atol=1e-6)


def test_seeded_init_is_deterministic_and_shape_errors_are_clear():
    a, b = make(seed=3), make(seed=3)
    for (n, p), q in zip(a.state_dict().items(), b.state_dict().values(), strict=True):
        assert torch.equal(p, q), n
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        a(torch.randn(2, 4), torch.rand(2), torch.randn(2, 5))
    with pytest.raises(ValueError, match=r"\(N, 5\)"):
        a(torch.randn(2, 3), torch.rand(2), torch.randn(2, 6))


def test_config_from_mapping():
    cfg = DenseUNetConfig.from_any({"widths": [64, 32], "embed_dim": 32})
    assert cfg.widths == (64, 32) and cfg.to_dict()["widths"] == [64, 32]
    assert DenseUNetConfig.from_any(None) == DenseUNetConfig()
    with pytest.raises(ValueError, match="unknown"):
        DenseUNetConfig.from_any({"width": [1]})
    with pytest.raises(ValueError, match="widths"):
        DenseUNetConfig(widths=())
