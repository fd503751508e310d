"""VP schedule: alpha/sigma against a hand computation, alpha^2 + sigma^2 = 1, lambda and its inverse."""

import math

import pytest
import torch

from cugro_ros.core.diffusion.schedule import VPSchedule


def hand_alpha(t: float, b0: float = 0.1, b1: float = 20.0) -> float:
    # alpha_t = exp(-t^2 (b1 - b0) / 4 - t b0 / 2)
    return math.exp(-t * t * (b1 - b0) / 4.0 - t * b0 / 2.0)


@pytest.mark.parametrize("t", [1e-5, 1e-3, 0.1, 0.5, 1.0])
def test_alpha_sigma_match_hand_computation(t):
    s = VPSchedule()
    a = hand_alpha(t)
    assert float(s.alpha(t)) == pytest.approx(a, rel=1e-12)
    assert float(s.sigma(t)) == pytest.approx(math.sqrt(1.0 - a * a), rel=1e-9)
    assert float(s.log_snr(t)) == pytest.approx(math.log(a / math.sqrt(1.0 - a * a)), rel=1e-9, abs=1e-9)


def test_known_values():
    s = VPSchedule()
    # t = 0.5: log alpha = -0.25 * 19.9 / 4 - 0.025 = -1.26875
    assert float(s.log_alpha(0.5)) == pytest.approx(-1.26875, abs=1e-12)
    # t = 1: log alpha = -19.9/4 - 0.05 = -5.025, alpha ~ 0.00657: x_1 is nearly pure noise
    assert float(s.alpha(1.0)) == pytest.approx(math.exp(-5.025), rel=1e-12)
    assert float(s.sigma(1.0)) > 0.9999


def test_alpha_sigma_on_unit_circle_and_monotone():
    s = VPSchedule()
    t = torch.linspace(1e-5, 1.0, 1001, dtype=torch.float64)
    a, sg = s.alpha(t), s.sigma(t)
    assert torch.allclose(a**2 + sg**2, torch.ones_like(t), atol=1e-12)
    assert torch.all(a[1:] < a[:-1]) and torch.all(sg[1:] > sg[:-1])
    assert torch.all(s.log_snr(t)[1:] < s.log_snr(t)[:-1])


def test_lambda_inversion():
    s = VPSchedule()
    t = torch.linspace(1e-4, 1.0, 500, dtype=torch.float64)
    assert torch.allclose(s.t_from_lambda(s.log_snr(t)), t, rtol=1e-8, atol=1e-10)
    lam = torch.linspace(-6.0, 8.0, 100, dtype=torch.float64)
    assert torch.allclose(s.log_snr(s.t_from_lambda(lam)), lam, atol=1e-8)


def test_other_betas_and_float32():
    s = VPSchedule(beta_min=0.5, beta_max=10.0)
    assert float(s.alpha(0.3)) == pytest.approx(hand_alpha(0.3, 0.5, 10.0), rel=1e-12)
    t32 = torch.tensor([0.2, 0.7], dtype=torch.float32)
    assert s.sigma(t32).dtype == torch.float32


def test_rejects_bad_parameters():
    with pytest.raises(ValueError, match="beta_min"):
        VPSchedule(beta_min=2.0, beta_max=1.0)
    with pytest.raises(ValueError, match="t_eps"):
        VPSchedule(t_eps=0.0)
