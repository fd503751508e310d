"""Which numbers from outside the models may take: finite, and inside the float32 range they compute in.

A finite float64 beyond float32's range (3.5e38, -1e300) becomes inf in the cast to the networks'
dtype and then NaN in the first matmul: such a value is refused like NaN, with its own reason.
"""

from __future__ import annotations

import math

import numpy as np

FLOAT32_MAX = float(np.finfo(np.float32).max)


class ObservationError(ValueError):
    """A vector the models cannot take; `reason` is `not_finite` or `overflow` (for counting)."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


class NonFiniteActionError(ArithmeticError):
    """A decision came out NaN/inf (an input the networks overflow on): never returned as an action."""


def check_model_input(values: np.ndarray, what: str = "observation") -> None:
    """Refuse NaN/inf and values beyond float32's range; raises ObservationError."""
    if not np.all(np.isfinite(values)):
        raise ObservationError(f"{what} contains NaN or inf", "not_finite")
    if np.any(np.abs(values) > FLOAT32_MAX):
        raise ObservationError(f"{what} has a value beyond float32's range (|x| > {FLOAT32_MAX:.4g}), the dtype "
                               "the networks compute in", "overflow")


def finite_or_none(value) -> float | None:
    """A JSON-safe number: float(value) when it is finite, else None (missing, NaN, inf, not a number)."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None
