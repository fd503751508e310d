"""The blow-out plant of a reversible pump-turbine (seed 002, the thesis's laboratory machine): a
reduced model of the water height h in the turbine housing. Ours, not the thesis's Simulink model
(which the thesis uses as a black box); docs/pump_turbine.md has the equations and the calibration.

Air balance of the housing's air cushion, written for the water height (A: housing cross-section,
folded into the rates):

    dh/dt = r_leak * G(g) * (h / h_max)^n_leak  -  r_air * a^n_valve,     0 <= h <= h_max
    G(g)  = 1 + gap_gain * (g - g_min) / (g_max - g_min)

- leakage: with the guide vanes closed, air escapes through the residual gap g and the tailwater
  pushes the water back up; the flow grows with the water column above the gap (h / h_max)^n_leak
  and with the opening through G(g). G is the thesis's behaviour, not an orifice law: the thesis
  notes (its 4.6) that in its simulation "a much larger opening requires just a minimum more
  compressed air supply"; gap_gain = 0.5 (50 % more leakage at g_max) mirrors that. An orifice law
  (flow proportional to g) would make g_max uncontrollable with the calibrated air rate.
- compressed air at constant supply pressure p (8 bar) pushes the water out; a in [0, 1] is the
  injection valve's opening (the thesis's air supply in %, / 100), n_valve its characteristic;
- the housing is full at h_max (the level cannot rise above the tailwater connection) and empty at 0.

Integrated with `substeps` explicit Euler steps per sample, the action held over the sample (ZOH).
The free constants (r_leak, r_air, n_leak, n_valve) are calibrated so that the thesis's Table 6
returns come out (core/pump_turbine/calibration.py).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np


class PlantError(ValueError):
    """A plant parameter outside its physical range; the message names the parameter and the reason."""


@dataclass(frozen=True)
class PlantParams:
    # Table 2 of the thesis
    h_max: float = 0.807            # m, maximum height (housing full)
    h_init: float = 0.767           # m, initial height
    h_blow_out: float = 0.639       # m, the runner is free of water below it
    h_crit: float = 0.2             # m, below it air may enter the tailwater
    pressure_bar: float = 8.0       # injected air pressure (constant; enters through r_air)
    g_min: float = 0.001            # m, minimal guide-vane opening (closed, with leakage)
    g_max: float = 0.034            # m, maximal guide-vane opening
    guide_vane: float = 0.001       # m, the opening of this task (g_min: the thesis's blow-out case)
    # Table 7: 120 s episodes sampled every 1 s (0.25 s as an option)
    sample_time: float = 1.0        # s
    episode_time: float = 120.0     # s
    # Calibrated constants of the reduced model (calibration.py; docs/pump_turbine.md)
    r_leak: float = 0.0748          # m/s, rise rate at g = g_min and h = h_max
    r_air: float = 0.1412           # m/s, fall rate at full air (a = 1)
    n_leak: float = 2.0             # exponent of the water column in the leakage
    n_valve: float = 2.25           # exponent of the injection valve characteristic
    gap_gain: float = 0.5           # extra leakage at g_max, relative (see G(g) above)
    substeps_per_s: int = 20        # Euler steps per second of simulated time

    def __post_init__(self) -> None:
        problems = []

        def need(ok: bool, name: str, why: str) -> None:
            if not ok:
                problems.append(f"{name}={getattr(self, name)!r}: {why}")

        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PlantError(f"plant parameter {f.name}={value!r}: must be a finite number")
        need(self.h_max > 0, "h_max", "the housing height must be > 0 m")
        need(0 <= self.h_crit < self.h_blow_out < self.h_max, "h_blow_out",
             f"needs h_crit ({self.h_crit}) < h_blow_out < h_max ({self.h_max})")
        need(0 <= self.h_init <= self.h_max, "h_init", f"the initial height must be in [0, h_max={self.h_max}] m")
        need(self.pressure_bar > 1.0, "pressure_bar", "compressed air must be above atmospheric pressure (1 bar)")
        need(0 < self.g_min < self.g_max, "g_min", f"needs 0 < g_min < g_max ({self.g_max}) m")
        need(self.g_min <= self.guide_vane <= self.g_max, "guide_vane",
             f"the opening must be in [g_min={self.g_min}, g_max={self.g_max}] m")
        need(self.sample_time > 0 and self.sample_time <= self.episode_time, "sample_time",
             "must be > 0 s and at most the episode time")
        steps = self.episode_time / self.sample_time
        need(abs(steps - round(steps)) < 1e-9, "episode_time", "must be a whole number of sample times")
        need(self.r_leak >= 0, "r_leak", "a leakage rate cannot be negative")
        need(self.r_air > 0, "r_air", "compressed air must push the water down (> 0 m/s)")
        need(self.n_leak >= 0 and self.n_valve > 0, "n_valve", "exponents: n_leak >= 0, n_valve > 0")
        need(self.gap_gain >= 0, "gap_gain", "a wider opening cannot leak less")
        need(self.substeps_per_s >= 1, "substeps_per_s", "must be >= 1")
        if problems:
            raise PlantError("invalid plant parameters: " + "; ".join(problems))

    @property
    def steps(self) -> int:
        """Samples per episode: t = 0, dt, ..., episode_time (121 at 1 s: Table 6's returns sum 121 rewards)."""
        return int(round(self.episode_time / self.sample_time)) + 1

    def replace(self, **changes) -> PlantParams:
        return dataclasses.replace(self, **changes)


def _clip_number(x: float, low: float, high: float) -> float:
    return low if x < low else high if x > high else x


def advance(params: PlantParams, h, air, guide_vane):
    """Heights one sample later: `air` in [0, 1] (valve opening), `guide_vane` in m. Vectorised over
    arrays; plain numbers in, a plain number out (the env's one plant, about 20x faster than 0-d arrays)."""
    n = max(1, int(round(params.substeps_per_s * params.sample_time)))
    dt = params.sample_time / n
    if all(isinstance(x, (int, float)) for x in (h, air, guide_vane)):
        clip, h, air, guide_vane = _clip_number, float(h), float(air), float(guide_vane)
    else:
        clip, h, guide_vane = np.clip, np.asarray(h, dtype=float), np.asarray(guide_vane, dtype=float)
    gap = (guide_vane - params.g_min) / (params.g_max - params.g_min)
    leak = params.r_leak * (1.0 + params.gap_gain * gap)
    push = params.r_air * clip(air, 0.0, 1.0) ** params.n_valve
    for _ in range(n):
        rise = leak * (h / params.h_max) ** params.n_leak if params.n_leak else leak
        h = clip(h + dt * (rise - push), 0.0, params.h_max)
    return h


def reward(params: PlantParams, h: np.ndarray, air: np.ndarray, air_prev: np.ndarray) -> np.ndarray:
    """Eq. 48: r = h_r - |a_t - a_{t-1}| - a_t with a in [0, 1] (% / 100) and
    h_r = -h_t above the blow-out height, +1 between the critical and the blow-out height, -1 below."""
    h = np.asarray(h, dtype=float)
    h_r = np.where(h >= params.h_blow_out, -h, np.where(h >= params.h_crit, 1.0, -1.0))
    return h_r - np.abs(air - air_prev) - air
