"""DSM loss: an oracle that predicts the true noise has ~zero loss, a zero model ~data_dim."""

import pytest
import torch

from cugro_ros.core.diffusion.loss import noise_prediction_loss
from cugro_ros.core.diffusion.schedule import VPSchedule

torch.set_num_threads(1)


def test_oracle_noise_predictor_has_zero_loss():
    s = VPSchedule()
    x0 = torch.rand(2048, 4, dtype=torch.float64) * 2 - 1

    def oracle(x_t, t, cond):  # recovers z = (x_t - alpha_t x0) / sigma_t through the closure over x0
        return (x_t - s.alpha(t)[:, None] * x0) / s.sigma(t)[:, None]

    loss = noise_prediction_loss(oracle, s, x0, None, torch.Generator().manual_seed(0))
    assert float(loss) < 1e-12


def test_zero_model_loss_is_data_dim_and_half_noise_is_quarter():
    s = VPSchedule()
    x0 = torch.rand(8192, 6) * 2 - 1
    zero = noise_prediction_loss(lambda x, t, c: torch.zeros_like(x), s, x0, None, torch.Generator().manual_seed(1))
    assert float(zero) == pytest.approx(6.0, rel=0.03)  # E sum_d z_d^2 = D (sum over dims, mean over batch)

    def half(x_t, t, cond):
        return 0.5 * (x_t - s.alpha(t)[:, None] * x0) / s.sigma(t)[:, None]

    assert float(noise_prediction_loss(half, s, x0, None, torch.Generator().manual_seed(1))) == \
        pytest.approx(6.0 / 4.0, rel=0.03)


def test_times_are_uniform_in_t_eps_1_and_condition_passed_through():
    s = VPSchedule(t_eps=1e-5)
    seen = {}

    def record(x_t, t, cond):
        seen["t"], seen["cond"] = t, cond
        return torch.zeros_like(x_t)

    cond = torch.randn(4096, 2)
    noise_prediction_loss(record, s, torch.zeros(4096, 1), cond, torch.Generator().manual_seed(2))
    t = seen["t"]
    assert t.min() >= 1e-5 and t.max() <= 1.0 and abs(float(t.mean()) - 0.5) < 0.02
    assert seen["cond"] is cond


def test_seeded_loss_is_deterministic_and_differentiable():
    torch.manual_seed(0)
    lin = torch.nn.Linear(3, 3)
    model = lambda x, t, c: lin(x)
    s = VPSchedule()
    x0 = torch.rand(64, 3)
    a = noise_prediction_loss(model, s, x0, None, torch.Generator().manual_seed(5))
    b = noise_prediction_loss(model, s, x0, None, torch.Generator().manual_seed(5))
    assert torch.equal(a, b)
    a.backward()
    assert lin.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="x0"):
        noise_prediction_loss(model, s, torch.rand(3), None)
