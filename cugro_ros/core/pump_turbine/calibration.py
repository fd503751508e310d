"""Calibrating the reduced plant against Table 6 of the thesis (1 s sample time):

    no action (a = 0 throughout)        -97.58   (both action spaces)
    best hysteresis controller           93.85   (discrete)
    best PID controller                  92.88   (continuous)

`calibrate(params)` finds the best controllers of a plant and reports the three returns; `fit`
searches the model's free constants (r_leak, r_air, n_leak, n_valve) so that all three come within
the tolerance, by coordinate search on the largest relative error. The constants it found are the
defaults of `PlantParams` (docs/pump_turbine.md); `cugro pump-turbine calibrate [--fit]` reruns it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cugro_ros.core.pump_turbine.controllers import best_hysteresis, best_pid, no_action_return
from cugro_ros.core.pump_turbine.plant import PlantError, PlantParams

TARGETS = {"no_action_return": -97.58, "hysteresis_return": 93.85, "pid_return": 92.88}
TOLERANCE = 0.01                      # relative, the 1 %
FREE = ("r_leak", "r_air", "n_leak", "n_valve")


def calibrate(params: PlantParams) -> dict[str, Any]:
    """The three returns of `params` with the best hysteresis and PID controllers found for it."""
    hysteresis, h_return = best_hysteresis(params)
    pid, p_return = best_pid(params)
    returns = {"no_action_return": no_action_return(params), "hysteresis_return": h_return, "pid_return": p_return}
    return {"returns": returns, "hysteresis": hysteresis, "pid": pid,
            "relative_errors": {k: abs(returns[k] - TARGETS[k]) / abs(TARGETS[k]) for k in TARGETS}}


def worst_error(result: dict[str, Any]) -> float:
    return max(result["relative_errors"].values())


def fit(start: PlantParams, rounds: int = 8, log: Callable[[str], None] = lambda text: None) -> PlantParams:
    """Coordinate search of the free constants from `start`: each round tries every constant scaled
    up and down by a shrinking factor and keeps a change that lowers the largest relative error."""
    best, best_err = start, worst_error(calibrate(start))
    factor = 1.5
    for r in range(rounds):
        improved = False
        for name in FREE:
            for scale in (factor, 1 / factor):
                value = getattr(best, name) * scale if getattr(best, name) else (0.5 if scale > 1 else 0.0)
                try:
                    candidate = best.replace(**{name: value})
                except PlantError:
                    continue
                err = worst_error(calibrate(candidate))
                if err < best_err:
                    best, best_err, improved = candidate, err, True
        log(f"round {r}: worst relative error {best_err:.4f} at " +
            ", ".join(f"{n}={getattr(best, n):.5g}" for n in FREE))
        if best_err <= TOLERANCE / 4:
            break
        if not improved:
            factor = 1 + (factor - 1) / 2
    return best
