"""Samplers on Gaussian mixtures with the EXACT noise predictor: sample statistics match the target."""

import math

import pytest
import torch

from cugro_ros.core.diffusion.analytic import GaussianMixtureDenoiser
from cugro_ros.core.diffusion.samplers import SOLVERS, DPMSolver3, Solver, get_solver, sample, time_grid
from cugro_ros.core.diffusion.schedule import VPSchedule

torch.set_num_threads(1)
SCHED = VPSchedule()
N = 4000

# 1-D target: 0.3 N(-0.45, 0.15^2) + 0.7 N(0.4, 0.2^2)
GMM1 = GaussianMixtureDenoiser([0.3, 0.7], [-0.45, 0.4], [0.15, 0.2])
# a stiffer one (narrow modes) for the ODE-accuracy comparison
NARROW = GaussianMixtureDenoiser([0.3, 0.7], [-0.5, 0.4], [0.1, 0.15])


def draw(model, solver, steps, n=N, d=1, cond=None, seed=0, **kw):
    return sample(model, SCHED, cond, n, d, solver=solver, steps=steps, generator=torch.Generator().manual_seed(seed),
                  **kw).double()


def split_stats(x):
    """weight of x < 0, mean and std of each side: the statistics the sampler must reproduce."""
    left, right = x[x < 0], x[x >= 0]
    return torch.tensor([len(left) / len(x), left.mean(), right.mean(), left.std(), right.std()])


# the same statistics of exact samples of p_0 (a split at 0 slightly mixes the modes, so compare like with like)
TARGET = split_stats(GMM1.sample_data(200_000, generator=torch.Generator().manual_seed(123))[:, 0])
TOL = torch.tensor([0.02, 0.03, 0.03, 0.03, 0.03])


def check_1d(x):
    err = (split_stats(x[:, 0]) - TARGET).abs()
    assert torch.all(err < TOL), f"|sample stats - target| = {err.tolist()} (weight, means, stds)"
    mean, std = GMM1.moments()
    assert float(x.mean()) == pytest.approx(float(mean), abs=0.02)
    assert float(x.std()) == pytest.approx(float(std), abs=0.02)


def test_target_statistics_are_those_of_the_mixture():
    assert TARGET[0] == pytest.approx(0.3 + 0.7 * 0.0228 - 0.3 * 0.0013, abs=0.01)  # P(x<0) incl. the tails
    assert TARGET[1] == pytest.approx(-0.45, abs=0.03) and TARGET[2] == pytest.approx(0.4, abs=0.03)


@pytest.mark.parametrize(("solver", "steps"), [("dpm_solver_3", 100), ("dpm_solver_3", 60), ("dpm_solver_3", 30),
                                               ("dpmpp_2m", 15), ("dpmpp_2m", 10),
                                               ("dpmpp_3m", 15), ("dpmpp_3m", 10)])
def test_1d_mixture_moments(solver, steps):
    check_1d(draw(GMM1, solver, steps))


def test_the_moment_check_can_fail():
    # three first-order steps do not transport the noise to the modes: the same check must reject them
    with pytest.raises(AssertionError):
        check_1d(draw(GMM1, "ddim", 3))


def test_2d_mixture_moments_and_weights():
    w = [0.2, 0.5, 0.3]
    mu = [[-0.6, -0.4], [0.1, 0.5], [0.6, -0.5]]
    sd = [[0.08, 0.12], [0.15, 0.06], [0.1, 0.1]]
    gmm = GaussianMixtureDenoiser(w, mu, sd)
    for solver, steps in [("dpm_solver_3", 60), ("dpmpp_2m", 15)]:
        x = draw(gmm, solver, steps, d=2, seed=1)
        comp = torch.cdist(x, torch.tensor(mu, dtype=torch.float64)).argmin(dim=1)
        for k in range(3):
            xs = x[comp == k]
            assert len(xs) / N == pytest.approx(w[k], abs=0.03), (solver, k)
            assert torch.allclose(xs.mean(0), torch.tensor(mu[k], dtype=torch.float64), atol=0.02), (solver, k)
            assert torch.allclose(xs.std(0), torch.tensor(sd[k], dtype=torch.float64), atol=0.015), (solver, k)


def test_conditional_mixture_per_row_and_repeat():
    # class 0: N(-0.5, 0.1^2); class 1: N(0.5, 0.2^2); a one-hot condition picks the class
    gmm = GaussianMixtureDenoiser([[1.0], [1.0]], [[-0.5], [0.5]], [[0.1], [0.2]])
    cond = torch.eye(2)  # 2 rows -> each row conditions n/2 consecutive samples
    x = draw(gmm, "dpmpp_2m", 15, n=2000, cond=cond)[:, 0]
    assert float(x[:1000].mean()) == pytest.approx(-0.5, abs=0.02)
    assert float(x[:1000].std()) == pytest.approx(0.1, abs=0.015)
    assert float(x[1000:].mean()) == pytest.approx(0.5, abs=0.02)
    assert float(x[1000:].std()) == pytest.approx(0.2, abs=0.015)
    x1 = draw(gmm, "dpmpp_2m", 15, n=1000, cond=torch.tensor([[0.0, 1.0]]))[:, 0]  # one row broadcast
    assert float(x1.mean()) == pytest.approx(0.5, abs=0.02)
    with pytest.raises(ValueError, match="rows"):
        draw(gmm, "dpmpp_2m", 5, n=5, cond=torch.eye(2))


def test_few_step_solvers_track_the_reference_ode_solution():
    # same initial noise -> the same probability-flow ODE trajectory: compare end points per sample
    ref = draw(NARROW, "dpm_solver_3", 600, n=1000, clip=False)
    err = {(s, k): float((draw(NARROW, s, k, n=1000, clip=False) - ref).abs().mean())
           for s, k in [("dpm_solver_3", 100), ("dpmpp_2m", 15), ("dpmpp_2m", 5), ("ddim", 15), ("dpmpp_3m", 15)]}
    assert err[("dpm_solver_3", 100)] < 1e-2
    assert err[("dpmpp_2m", 15)] < 2e-2
    assert err[("dpmpp_2m", 15)] < err[("ddim", 15)]      # second order beats first order at equal NFE
    assert err[("dpmpp_2m", 15)] < err[("dpmpp_2m", 5)]   # and converges with steps
    assert err[("dpmpp_3m", 15)] < err[("dpmpp_2m", 15)]  # third order multistep: closer still


def test_clip_and_determinism():
    wide = GaussianMixtureDenoiser([1.0], [0.9], [0.3])  # mass outside [-1, 1]
    x = draw(wide, "dpmpp_2m", 10, n=500)
    assert x.max() == 1.0 and x.min() >= -1.0
    assert draw(wide, "dpmpp_2m", 10, n=500, clip=False).max() > 1.0
    assert torch.equal(draw(GMM1, "dpm_solver_3", 12, seed=7), draw(GMM1, "dpm_solver_3", 12, seed=7))
    assert not torch.equal(draw(GMM1, "dpm_solver_3", 12, seed=7), draw(GMM1, "dpm_solver_3", 12, seed=8))


def test_nfe_equals_steps_and_singlestep_orders():
    calls = []

    def counting(x, t, c):
        calls.append(float(t[0]))
        return torch.zeros_like(x)

    for solver in SOLVERS:
        for steps in (1, 2, 3, 4, 5, 10, 15, 100):
            calls.clear()
            sample(counting, SCHED, None, 4, 2, solver=solver, steps=steps)
            assert len(calls) == steps, (solver, steps)
            assert calls[0] == 1.0 and min(calls) > 1e-3
    # time-uniform singlestep DPM-Solver-3: the intermediate times are the grid points (as the reference)
    calls.clear()
    sample(counting, SCHED, None, 4, 2, solver="dpm_solver_3", steps=6)
    assert calls == pytest.approx(time_grid(SCHED, 6, "time_uniform")[:-1])
    plan = DPMSolver3().plan(SCHED, 100)
    assert [p[0] for p in plan] == [3] * 33 + [1]  # 100 = 3 * 33 + 1


def test_time_grids():
    g = time_grid(SCHED, 10, "logSNR")
    lam = [float(SCHED.log_snr(t)) for t in g]
    assert g[0] == 1.0 and g[-1] == 1e-3
    assert max(abs((b - a) - (lam[1] - lam[0])) for a, b in zip(lam[:-1], lam[1:], strict=True)) < 1e-9
    assert time_grid(SCHED, 4, "time_uniform") == pytest.approx([1.0, 0.75025, 0.5005, 0.25075, 1e-3])
    with pytest.raises(ValueError, match="skip_type"):
        time_grid(SCHED, 4, "cosine")
    with pytest.raises(ValueError, match="steps"):
        time_grid(SCHED, 0, "logSNR")


def test_registry():
    assert {"dpm_solver_3", "dpmpp_2m", "dpmpp_3m", "ddim"} <= set(SOLVERS)
    assert isinstance(get_solver("dpmpp_2m", skip_type="time_uniform"), Solver)
    with pytest.raises(ValueError, match="unknown solver"):
        get_solver("rk45")
    s = get_solver("dpm_solver_3")
    assert get_solver(s) is s
    assert math.isfinite(float(draw(GMM1, s, 9, n=10).sum()))
