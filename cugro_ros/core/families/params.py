"""Task parameters: how a family's per-task parameters are checked and sampled."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


class TaskSpecError(ValueError):
    """A task spec or family definition is invalid; the message names the offending field."""


def check_int(value: Any, where: str, low: int, high: int | None = None) -> int:
    """`value` if it is an int (not a bool) in [low, high] (no upper end when None); TaskSpecError naming `where`."""
    if isinstance(value, bool) or not isinstance(value, int) or value < low or (high is not None and value > high):
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise TaskSpecError(f"{where} must be an integer {bound}, got {value!r}")
    return value


def python_int(value: Any) -> Any:
    """numpy integers as ints (a count or seed computed in code); anything else unchanged, for check_int."""
    return int(value) if isinstance(value, np.integer) else value


def check_number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TaskSpecError(f"{where} must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise TaskSpecError(f"{where} must be finite, got {value}")
    return float(value)


@dataclass(frozen=True)
class ScalarParam:
    """A float parameter drawn uniformly from [low, high] (`high_open`: [low, high))."""

    name: str
    low: float
    high: float
    high_open: bool = False

    def check(self, value: Any, where: str) -> None:
        check_number(value, f"{where}.{self.name}")
        above = value >= self.high if self.high_open else value > self.high
        if value < self.low or above:
            bracket = ")" if self.high_open else "]"
            raise TaskSpecError(
                f"{where}.{self.name}={value} is out of range [{self.low}, {self.high}{bracket}"
            )

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class VectorParam:
    """A list of `size` floats, each drawn uniformly from [low, high]."""

    name: str
    size: int
    low: float
    high: float

    def check(self, value: Any, where: str) -> None:
        if not isinstance(value, (list, tuple)):
            raise TaskSpecError(f"{where}.{self.name} must be a list, got {type(value).__name__}")
        if len(value) != self.size:
            raise TaskSpecError(f"{where}.{self.name} must have {self.size} entries, got {len(value)}")
        for i, v in enumerate(value):
            ScalarParam(f"{self.name}[{i}]", self.low, self.high).check(v, where)

    def sample(self, rng: np.random.Generator) -> list[float]:
        return [float(x) for x in rng.uniform(self.low, self.high, size=self.size)]


Param = ScalarParam | VectorParam


def check_keyword_value(value: Any, where: str) -> None:
    """A value a task passes to an env constructor: a finite number, a bool, a string, or a list of these.

    Task specs travel as JSON in files and messages, so nothing else can round-trip exactly.
    """
    if isinstance(value, (bool, str)):
        return
    if isinstance(value, (int, float)):
        check_number(value, where)
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            if isinstance(item, (list, tuple)):
                raise TaskSpecError(f"{where}[{i}] must be a number, bool or string, not a nested list")
            check_keyword_value(item, f"{where}[{i}]")
        return
    raise TaskSpecError(f"{where} must be a number, bool, string or list of these, got {type(value).__name__}")
