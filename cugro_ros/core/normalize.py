"""Per-task min-max normalisation to [-1, 1], the space the diffusion models work in.

    x_norm = (x - center) / half_range,   center = (max + min) / 2,   half_range = (max - min) / 2

A dimension whose range is below `min_range` (constant in the data, e.g. a fixed joint) gets
half_range = 1: its constant value maps to 0 and back, with no division by zero. Works on numpy arrays
and torch tensors (returns the same kind, dtype and device as the input). `to_dict`/`from_dict` use plain
lists and floats, for JSON checkpoints.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np
import torch

ArrayT = TypeVar("ArrayT", np.ndarray, torch.Tensor)


class MinMaxNormalizer:
    def __init__(self, low: Any = None, high: Any = None, min_range: float = 1e-6) -> None:
        self.min_range = float(min_range)
        self.low: np.ndarray | None = None
        self.high: np.ndarray | None = None
        if low is not None or high is not None:
            self._set(np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64))

    def _set(self, low: np.ndarray, high: np.ndarray) -> None:
        if low.ndim != 1 or low.shape != high.shape or low.size == 0:
            raise ValueError(f"MinMaxNormalizer: low/high must be equal-length 1-D, got {low.shape}, {high.shape}")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("MinMaxNormalizer: low/high contain non-finite values")
        if np.any(high < low):
            raise ValueError(f"MinMaxNormalizer: high < low in dimension(s) {np.flatnonzero(high < low).tolist()}")
        self.low, self.high = low, high
        self.center = (high + low) / 2.0
        half = (high - low) / 2.0
        self.half_range = np.where(high - low < self.min_range, 1.0, half)  # constant dims: no division by ~0

    @property
    def fitted(self) -> bool:
        return self.low is not None

    @property
    def dim(self) -> int:
        self._require()
        return int(self.low.size)

    @property
    def constant_dims(self) -> list[int]:
        self._require()
        return np.flatnonzero(self.high - self.low < self.min_range).tolist()

    def fit(self, x: np.ndarray | torch.Tensor) -> MinMaxNormalizer:
        arr = x.detach().cpu().double().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] == 0:
            raise ValueError(f"MinMaxNormalizer.fit expects a non-empty (N, dim) array, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
            raise ValueError(f"MinMaxNormalizer.fit: non-finite values in row(s) {bad[:5].tolist()}")
        self._set(arr.min(axis=0), arr.max(axis=0))
        return self

    def _require(self) -> None:
        if self.low is None:
            raise RuntimeError("MinMaxNormalizer used before fit()/from_dict()")

    def _params(self, x: ArrayT) -> tuple[Any, Any]:
        self._require()
        if x.shape[-1] != self.low.size:
            raise ValueError(f"MinMaxNormalizer: last dimension {x.shape[-1]} != fitted dimension {self.low.size}")
        if isinstance(x, torch.Tensor):
            dtype = x.dtype if x.is_floating_point() else torch.float32
            return (torch.as_tensor(self.center, dtype=dtype, device=x.device),
                    torch.as_tensor(self.half_range, dtype=dtype, device=x.device))
        dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
        return self.center.astype(dtype), self.half_range.astype(dtype)

    def normalize(self, x: ArrayT) -> ArrayT:
        if not isinstance(x, torch.Tensor):
            x = np.asarray(x)
        center, half = self._params(x)
        return (x - center) / half

    def denormalize(self, x: ArrayT) -> ArrayT:
        if not isinstance(x, torch.Tensor):
            x = np.asarray(x)
        center, half = self._params(x)
        return x * half + center

    def to_dict(self) -> dict[str, Any]:
        self._require()
        return {"low": self.low.tolist(), "high": self.high.tolist(), "min_range": self.min_range}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MinMaxNormalizer:
        for key in ("low", "high"):
            if key not in d:
                raise ValueError(f"MinMaxNormalizer.from_dict: missing field '{key}'")
            if not isinstance(d[key], list | tuple) or not all(isinstance(v, int | float) for v in d[key]):
                raise ValueError(f"MinMaxNormalizer.from_dict: field '{key}' must be a list of numbers")
        min_range = d.get("min_range", 1e-6)
        if not isinstance(min_range, int | float) or not math.isfinite(min_range) or min_range < 0:
            raise ValueError(f"MinMaxNormalizer.from_dict: field 'min_range' must be a number >= 0, got {min_range}")
        return cls(d["low"], d["high"], min_range=float(min_range))

    def __repr__(self) -> str:
        return f"MinMaxNormalizer(dim={self.dim})" if self.fitted else "MinMaxNormalizer(unfitted)"
