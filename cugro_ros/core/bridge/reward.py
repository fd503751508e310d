"""A mapping's reward function 'module:function', imported only when transitions are assembled.

The mapping's check refused the standard library and private names before anything was imported
(core/code_reference.py); here the module is imported and the attribute must be a function,
called fn(obs, action, next_obs) -> float with float64 vectors.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from cugro_ros.core.bridge.mapping import IOMapping, MappingError
from cugro_ros.core.code_reference import import_reference

RewardFunction = Callable[[np.ndarray, np.ndarray, np.ndarray], float]


class RewardFunctionError(ValueError):
    """The reward function raised or returned something that is not a number."""


def load_reward_function(mapping: IOMapping) -> RewardFunction:
    """Import the mapping's reward.function; MappingError naming the file and key when that fails."""
    ref = mapping.reward.function if mapping.reward is not None else ""
    where = f"{mapping.source}: reward.function '{ref}'"
    return import_reference(ref, where, MappingError)


def call_reward(fn: RewardFunction, ref: str, obs: np.ndarray, action: np.ndarray, next_obs: np.ndarray) -> float:
    """fn's reward as a float (NaN where it returned NaN: the caller drops that step)."""
    try:
        value = fn(obs.copy(), action.copy(), next_obs.copy())   # copies: the function may not edit the data
    except Exception as exc:  # noqa: BLE001 - the user's function failing is reported with its name
        raise RewardFunctionError(f"reward function {ref} raised {type(exc).__name__}: {exc}") from None
    try:
        return float(value)
    except (TypeError, ValueError):
        raise RewardFunctionError(f"reward function {ref} returned {type(value).__name__}, not a number") from None
