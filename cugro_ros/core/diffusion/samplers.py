"""ODE samplers for a noise-prediction VP diffusion model: swappable solvers, looked up by name.

Each solver integrates the probability-flow ODE from t_start = 1 (x ~ N(0, I)) down to t_end = 1e-3
(DPM-Solver's default end time for this schedule) with a fixed number of network evaluations (NFE =
`steps`). The coefficients of a (solver, schedule, steps) plan are computed once in float64 and cached
as Python floats, so one solver step costs one batched network call plus a few fused tensor ops.

Registered solvers (`SOLVERS`):

- "dpm_solver_3": singlestep DPM-Solver of order 3 (Lu et al. 2022, "DPM-Solver-fast"), noise
  prediction, on a time-uniform grid of `steps` + 1 points; the steps are split into order-3 steps
  (with one order-2 and/or order-1 step at the end so that NFE == steps), each order-3 step using the
  two grid points inside it as its intermediate times. This is what the CuGRO/SfBC reference calls
  (`dpm_solver.sample(x, steps, order=3)`, skip 'time_uniform', method 'singlestep', t_end 1e-3), so
  the "100-step DPM-Solver" baseline is the reference's sampler, not an approximation of it.
- "dpmpp_2m": multistep DPM-Solver++(2M) (Lu et al. 2022b), data prediction, logSNR-uniform steps by
  default (the few-step choice recommended by DPM-Solver for low-dimensional data); first step order 1;
  with fewer than 10 steps the last step is order 1 too ("lower_order_final", as DPM-Solver v2).
- "dpmpp_3m": multistep DPM-Solver++ of order 3 (same NFE and cost per step as 2M).
- "ddim": DPM-Solver-1 (= DDIM, first-order exponential integrator), a baseline.

Add a solver by subclassing `Solver` and decorating it with `@register_solver`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import torch
from torch import Tensor

from cugro_ros.core.diffusion.schedule import VPSchedule

# The sampler every acting path defaults to (SfBC acts with 15 steps); the config, the behavior model
# and the acting functions take their defaults from here.
DEFAULT_SOLVER = "dpmpp_2m"
DEFAULT_STEPS = 15

EpsFn = Callable[[Tensor, float], Tensor]  # eps(x, t): t is one time shared by all rows of x

SKIP_TYPES = ("time_uniform", "logSNR", "time_quadratic")


def time_grid(
    schedule: VPSchedule, steps: int, skip_type: str, t_start: float = 1.0, t_end: float = 1e-3
) -> list[float]:
    """The steps + 1 times t_0 = t_start > ... > t_steps = t_end (DPM-Solver's `get_time_steps`)."""
    if steps < 1:
        raise ValueError(f"sampler steps must be >= 1, got {steps}")
    if not (0.0 < t_end < t_start <= 1.0):
        raise ValueError(f"sampler needs 0 < t_end < t_start <= 1, got t_start={t_start}, t_end={t_end}")
    if skip_type == "time_uniform":
        ts = torch.linspace(t_start, t_end, steps + 1, dtype=torch.float64)
    elif skip_type == "logSNR":
        lam = torch.linspace(float(schedule.log_snr(t_start)), float(schedule.log_snr(t_end)), steps + 1,
                             dtype=torch.float64)
        ts = schedule.t_from_lambda(lam)
    elif skip_type == "time_quadratic":
        ts = torch.linspace(math.sqrt(t_start), math.sqrt(t_end), steps + 1, dtype=torch.float64) ** 2
    else:
        raise ValueError(f"unknown skip_type '{skip_type}'; known: {', '.join(SKIP_TYPES)}")
    ts = ts.tolist()
    ts[0], ts[-1] = t_start, t_end  # exact end points
    return ts


@dataclass(frozen=True)
class _Point:
    """Schedule values at one time, as Python floats."""

    t: float
    log_alpha: float
    alpha: float
    sigma: float
    lam: float


def _points(schedule: VPSchedule, ts: list[float]) -> list[_Point]:
    t = torch.tensor(ts, dtype=torch.float64)
    la, sg, lm = schedule.log_alpha(t).tolist(), schedule.sigma(t).tolist(), schedule.log_snr(t).tolist()
    return [_Point(ti, a, math.exp(a), s, m) for ti, a, s, m in zip(ts, la, sg, lm, strict=True)]


class Solver(ABC):
    """A fixed-step ODE solver. `plan` is pure (cached); `solve` runs it on a batch."""

    name: str = ""
    default_skip: str = "time_uniform"

    def __init__(self, skip_type: str | None = None, t_start: float = 1.0, t_end: float = 1e-3) -> None:
        self.skip_type = skip_type or self.default_skip
        if self.skip_type not in SKIP_TYPES:
            raise ValueError(f"unknown skip_type '{self.skip_type}'; known: {', '.join(SKIP_TYPES)}")
        self.t_start, self.t_end = float(t_start), float(t_end)

    def plan(self, schedule: VPSchedule, steps: int) -> tuple:
        return _cached_plan(type(self), schedule, int(steps), self.skip_type, self.t_start, self.t_end)

    @classmethod
    @abstractmethod
    def make_plan(cls, points: list[_Point]) -> tuple:
        """Coefficients for the grid `points` (steps + 1 of them)."""

    @abstractmethod
    def run(self, eps_fn: EpsFn, x: Tensor, plan: tuple) -> Tensor:
        """Integrate from x ~ N(0, I) at t_start; may update x in place."""

    def solve(self, eps_fn: EpsFn, x: Tensor, schedule: VPSchedule, steps: int) -> Tensor:
        return self.run(eps_fn, x, self.plan(schedule, steps))


@lru_cache(maxsize=256)
def _cached_plan(cls: type[Solver], schedule: VPSchedule, steps: int, skip_type: str, t_start: float,
                 t_end: float) -> tuple:
    return cls.make_plan(_points(schedule, time_grid(schedule, steps, skip_type, t_start, t_end)))


SOLVERS: dict[str, type[Solver]] = {}


def register_solver(cls: type[Solver]) -> type[Solver]:
    if not cls.name:
        raise ValueError(f"solver class {cls.__name__} has no name")
    SOLVERS[cls.name] = cls
    return cls


def get_solver(solver: str | Solver, **kwargs: Any) -> Solver:
    if isinstance(solver, Solver):
        return solver
    try:
        return SOLVERS[solver](**kwargs)
    except KeyError:
        raise ValueError(f"unknown solver '{solver}'; known: {', '.join(sorted(SOLVERS))}") from None


# -- noise-prediction DPM-Solver (singlestep) -----------------------------------------------------------

def _singlestep_orders(steps: int, order: int = 3) -> list[int]:
    """DPM-Solver-fast's split of `steps` NFE into singlestep orders (`get_orders_for_singlestep_solver`)."""
    if order == 3:
        k = steps // 3 + 1
        if steps % 3 == 0:
            return [3] * (k - 2) + [2, 1]
        if steps % 3 == 1:
            return [3] * (k - 1) + [1]
        return [3] * (k - 1) + [2]
    if order == 2:
        return [2] * (steps // 2) + [1] * (steps % 2)
    return [1] * steps


@register_solver
class DPMSolver3(Solver):
    """Singlestep DPM-Solver-3 (noise prediction, solver_type 'dpm_solver'); Lu et al. 2022, Alg. 1-2.

    With h = lambda_t - lambda_s, r1 = (lambda_s1 - lambda_s)/h, r2 = (lambda_s2 - lambda_s)/h:
      x_s1 = (alpha_s1/alpha_s) x - sigma_s1 (e^{r1 h} - 1) eps_s
      x_s2 = (alpha_s2/alpha_s) x - sigma_s2 (e^{r2 h} - 1) eps_s
             - (r2/r1) sigma_s2 ((e^{r2 h} - 1)/(r2 h) - 1) (eps_s1 - eps_s)
      x_t  = (alpha_t/alpha_s) x - sigma_t (e^h - 1) eps_s - (1/r2) sigma_t ((e^h - 1)/h - 1) (eps_s2 - eps_s)
    Order 2: x_t = (alpha_t/alpha_s) x - sigma_t (e^h - 1) eps_s - (1/(2 r1)) sigma_t (e^h - 1) (eps_s1 - eps_s).
    Order 1 (DDIM): x_t = (alpha_t/alpha_s) x - sigma_t (e^h - 1) eps_s.
    """

    name = "dpm_solver_3"
    default_skip = "time_uniform"
    order = 3

    @classmethod
    def make_plan(cls, points: list[_Point]) -> tuple:
        plan, i = [], 0
        for order in _singlestep_orders(len(points) - 1, cls.order):
            s, t = points[i], points[i + order]
            h = t.lam - s.lam
            ratio_t, e_h = math.exp(t.log_alpha - s.log_alpha), math.expm1(h)
            if order == 1:
                plan.append((1, s.t, ratio_t, -t.sigma * e_h))
            elif order == 2:
                s1 = points[i + 1]
                r1 = (s1.lam - s.lam) / h
                plan.append((2, s.t, s1.t,
                             math.exp(s1.log_alpha - s.log_alpha), -s1.sigma * math.expm1(r1 * h),  # x_s1
                             ratio_t, -t.sigma * e_h, -(0.5 / r1) * t.sigma * e_h))                  # x_t
            else:
                s1, s2 = points[i + 1], points[i + 2]
                r1, r2 = (s1.lam - s.lam) / h, (s2.lam - s.lam) / h
                e_r2h = math.expm1(r2 * h)
                plan.append((3, s.t, s1.t, s2.t,
                             math.exp(s1.log_alpha - s.log_alpha), -s1.sigma * math.expm1(r1 * h),   # x_s1
                             math.exp(s2.log_alpha - s.log_alpha), -s2.sigma * e_r2h,                # x_s2
                             -(r2 / r1) * s2.sigma * (e_r2h / (r2 * h) - 1.0),
                             ratio_t, -t.sigma * e_h, -(1.0 / r2) * t.sigma * (e_h / h - 1.0)))      # x_t
            i += order
        return tuple(plan)

    def run(self, eps_fn: EpsFn, x: Tensor, plan: tuple) -> Tensor:
        for step in plan:
            if step[0] == 1:
                _, ts, a_t, b_t = step
                x = x.mul(a_t).add_(eps_fn(x, ts), alpha=b_t)
            elif step[0] == 2:
                _, ts, ts1, a1, b1, a_t, b_t, c_t = step
                e_s = eps_fn(x, ts)
                e_s1 = eps_fn(x.mul(a1).add_(e_s, alpha=b1), ts1)
                x = x.mul(a_t).add_(e_s, alpha=b_t).add_(e_s1 - e_s, alpha=c_t)
            else:
                _, ts, ts1, ts2, a1, b1, a2, b2, c2, a_t, b_t, c_t = step
                e_s = eps_fn(x, ts)
                e_s1 = eps_fn(x.mul(a1).add_(e_s, alpha=b1), ts1)
                x_s2 = x.mul(a2).add_(e_s, alpha=b2).add_(e_s1 - e_s, alpha=c2)
                e_s2 = eps_fn(x_s2, ts2)
                x = x.mul(a_t).add_(e_s, alpha=b_t).add_(e_s2 - e_s, alpha=c_t)
        return x


@register_solver
class DDIM(Solver):
    """DPM-Solver-1 (= DDIM): x_t = (alpha_t/alpha_s) x - sigma_t (e^h - 1) eps_s."""

    name = "ddim"
    default_skip = "logSNR"

    @classmethod
    def make_plan(cls, points: list[_Point]) -> tuple:
        return tuple((s.t, math.exp(t.log_alpha - s.log_alpha), -t.sigma * math.expm1(t.lam - s.lam))
                     for s, t in zip(points[:-1], points[1:], strict=True))

    def run(self, eps_fn: EpsFn, x: Tensor, plan: tuple) -> Tensor:
        for ts, a_t, b_t in plan:
            x = x.mul(a_t).add_(eps_fn(x, ts), alpha=b_t)
        return x


# -- data-prediction DPM-Solver++ (multistep) -----------------------------------------------------------

class _DPMSolverPPMultistep(Solver):
    """Multistep DPM-Solver++ (Lu et al. 2022b), data prediction x0 = (x - sigma eps) / alpha.

    Step i (t_{i-1} -> t_i), h = lambda_{t_i} - lambda_{t_{i-1}}, m_j = x0 predicted j steps back:
      order 1: x_{t_i} = (sigma_i/sigma_{i-1}) x - alpha_i (e^{-h} - 1) m_0
      order 2: x_{t_i} = (sigma_i/sigma_{i-1}) x - alpha_i (e^{-h} - 1) (m_0 + D1_0 / 2),
               D1_0 = (m_0 - m_1) / r0, r0 = h_{i-1} / h
      order 3: x_{t_i} = (sigma_i/sigma_{i-1}) x - alpha_i (e^{-h} - 1) m_0 + alpha_i ((e^{-h} - 1)/h + 1) D1
               - alpha_i ((e^{-h} - 1 + h)/h^2 - 1/2) D2, with D1_1 = (m_1 - m_2) / r1, r1 = h_{i-2} / h,
               D1 = D1_0 + r0/(r0 + r1) (D1_0 - D1_1), D2 = (D1_0 - D1_1)/(r0 + r1)
    The first steps warm up with lower orders; with fewer than 10 steps the final steps use lower orders too
    ("lower_order_final", as DPM-Solver v2). Each step is stored as (t of the network call, a, b, c_x, c0, c1,
    c2) with x0 = a x + b eps and x_{t_i} = c_x x + c0 m_0 + c1 m_1 + c2 m_2.
    """

    default_skip = "logSNR"
    order = 2
    lower_order_final_below = 10

    @classmethod
    def make_plan(cls, points: list[_Point]) -> tuple:
        steps = len(points) - 1
        plan, hs = [], []
        for i in range(1, steps + 1):
            s, t = points[i - 1], points[i]
            h = t.lam - s.lam
            order = min(cls.order, i)
            if steps < cls.lower_order_final_below:
                order = min(order, steps + 1 - i)
            phi = -t.alpha * math.expm1(-h)                       # -alpha_t (e^{-h} - 1)
            if order == 1:
                c = (phi, 0.0, 0.0)
            elif order == 2:
                r0 = hs[-1] / h
                c = (phi * (1.0 + 0.5 / r0), -phi * 0.5 / r0, 0.0)
            else:
                r0, r1 = hs[-1] / h, hs[-2] / h
                d1_0 = (1.0 / r0, -1.0 / r0, 0.0)
                d1_1 = (0.0, 1.0 / r1, -1.0 / r1)
                w = r0 / (r0 + r1)
                d1 = tuple((1.0 + w) * u - w * v for u, v in zip(d1_0, d1_1, strict=True))
                d2 = tuple((u - v) / (r0 + r1) for u, v in zip(d1_0, d1_1, strict=True))
                b_coef = t.alpha * (math.expm1(-h) / h + 1.0)
                c_coef = -t.alpha * ((math.expm1(-h) + h) / h**2 - 0.5)
                c = tuple((phi if j == 0 else 0.0) + b_coef * d1[j] + c_coef * d2[j] for j in range(3))
            plan.append((s.t, 1.0 / s.alpha, -s.sigma / s.alpha, t.sigma / s.sigma, *c))
            hs.append(h)
        return tuple(plan)

    def run(self, eps_fn: EpsFn, x: Tensor, plan: tuple) -> Tensor:
        m1 = m2 = None
        for ts, a, b, c_x, c0, c1, c2 in plan:
            m0 = x.mul(a).add_(eps_fn(x, ts), alpha=b)           # x0 = (x - sigma eps) / alpha
            x = x.mul(c_x).add_(m0, alpha=c0)
            if c1 != 0.0:
                x.add_(m1, alpha=c1)
            if c2 != 0.0:
                x.add_(m2, alpha=c2)
            m1, m2 = m0, m1
        return x


@register_solver
class DPMSolverPP2M(_DPMSolverPPMultistep):
    """DPM-Solver++(2M): the few-step default for acting."""

    name = "dpmpp_2m"
    order = 2


@register_solver
class DPMSolverPP3M(_DPMSolverPPMultistep):
    """DPM-Solver++(3M): third-order multistep variant (same cost per step as 2M)."""

    name = "dpmpp_3m"
    order = 3


# -- the entry point --------------------------------------------------------------------------------------

def _eps_fn(model: Any, cond: Tensor | None, n: int) -> EpsFn:
    rows = 1 if cond is None else cond.shape[0]
    if cond is not None and rows not in (1, n) and n % rows:
        raise ValueError(f"condition has {rows} rows: need 1, n={n} or a divisor of n")
    repeat = n // rows if rows not in (1, n) else 1
    if hasattr(model, "bind_condition") and cond is not None:
        return model.bind_condition(cond, repeat=repeat)
    if cond is not None and repeat > 1:
        cond = cond.repeat_interleave(repeat, dim=0)

    def eps_fn(x: Tensor, t: float) -> Tensor:
        c = cond if cond is None or cond.shape[0] == x.shape[0] else cond.expand(x.shape[0], -1)
        return model(x, torch.full((x.shape[0],), t, dtype=x.dtype, device=x.device), c)

    return eps_fn


def sample(
    model: Any,
    schedule: VPSchedule,
    cond: Tensor | None,
    n: int,
    data_dim: int,
    solver: str | Solver = DEFAULT_SOLVER,
    steps: int = DEFAULT_STEPS,
    generator: torch.Generator | None = None,
    clip: bool = True,
    skip_type: str | None = None,
    t_end: float = 1e-3,
    noise: Tensor | None = None,
) -> Tensor:
    """Draw n samples x ~ p_theta(x | cond), shape (n, data_dim), in the model's normalised space.

    `model` is a noise predictor model(x_t, t, cond) -> eps (a `DenseUNet`, whose `bind_condition` fast
    path is used, or any callable). `cond` has 1 row (shared by all samples), n rows (one per sample) or
    n / r rows (row i conditions samples i*r .. (i+1)*r - 1). The initial noise x_1 ~ N(0, I) is drawn
    from `generator`; the ODE solve is deterministic after that. With `clip` samples are clamped to
    [-1, 1], the range of the min-max normalised data. `noise` (n, data_dim) is x_1 drawn by the caller
    instead (data-parallel generation: each rank solves its rows of a batch whose noise all ranks drew).
    """
    if n < 1 or data_dim < 1:
        raise ValueError(f"sample needs n >= 1 and data_dim >= 1, got n={n}, data_dim={data_dim}")
    kwargs = {"t_end": t_end} if skip_type is None else {"skip_type": skip_type, "t_end": t_end}
    solver_obj = get_solver(solver, **kwargs)
    try:
        param = next(model.parameters())
        dtype, device = param.dtype, param.device
    except (AttributeError, StopIteration):
        dtype, device = torch.float32, torch.device("cpu") if cond is None else cond.device
    with torch.no_grad():
        if noise is None:
            x = torch.randn(n, data_dim, generator=generator, dtype=dtype, device=device)
        elif tuple(noise.shape) != (n, data_dim):
            raise ValueError(f"sample: noise must be ({n}, {data_dim}), got {tuple(noise.shape)}")
        else:
            x = noise.to(dtype=dtype, device=device).clone()
        if cond is not None:
            cond = cond.to(dtype=dtype, device=device)
        x = solver_obj.solve(_eps_fn(model, cond, n), x, schedule, steps)
        return x.clamp_(-1.0, 1.0) if clip else x
