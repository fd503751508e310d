"""Compute precision per learner phase: fp32, or bf16 autocast with fp32 master weights.

    with compute_precision("bf16", device):      # linear/matmul in bf16 on the CPU's AMX units or a GPU
        loss = model.loss(x)                      # the network's output is bf16 ...
    loss.backward()                               # ... the loss, the optimiser and the ODE state stay fp32

Under autocast only the listed ops (linear, matmul, conv) run in bf16; the noise-prediction loss
`(eps - z)^2` and every sampler update combine the bf16 network output with fp32 tensors, which
promotes them to fp32, so losses and ODE states are fp32 without extra casts. Weights are never
stored in bf16: a checkpoint is the same whichever precision trained it (its manifest's config
records which), and loads for acting in either.
"""

from __future__ import annotations

import contextlib
import functools

import torch

PRECISIONS = ("fp32", "bf16", "auto")


class PrecisionError(ValueError):
    """A precision this device cannot run."""


def native_bf16(device: torch.device | str) -> bool:
    """Whether `device` has bf16 matrix units: a CUDA GPU with bf16 support, or a CPU with AMX tiles or
    AVX512-BF16 (oneDNN's bf16 kernels). Without them bf16 is emulated: on an AVX2-only CPU a bf16
    matmul ran at 1.2 GFLOP/s against 54 in fp32 (benchmarks/bench_training.py)."""
    return _native_bf16(torch.device(device))


@functools.cache
def _native_bf16(device: torch.device) -> bool:
    # Cached: `compute_precision` resolves `auto` at every training step, the hardware does not change.
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    cpu = torch.cpu
    return bool(getattr(cpu, "_is_amx_tile_supported", lambda: False)()
                or getattr(cpu, "_is_avx512_bf16_supported", lambda: False)())


def resolve_precision(precision: str, device: torch.device | str) -> str:
    """`auto` -> bf16 where the device has native bf16 matrix units, else fp32; others unchanged."""
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    return precision


def check_precision(precision: str, device: torch.device | str, where: str = "precision") -> None:
    """Refuse an unknown precision, or bf16 on a CUDA device without bf16 support; raises PrecisionError."""
    if precision not in PRECISIONS:
        raise PrecisionError(f"{where} must be one of {list(PRECISIONS)}, got {precision!r}")
    device = torch.device(device)
    if precision == "bf16" and device.type == "cuda" and not torch.cuda.is_bf16_supported():
        raise PrecisionError(f"{where}: bf16 asked for, but {torch.cuda.get_device_name(device)} does not support "
                             "it (use fp32)")


def compute_precision(precision: str, device: torch.device | str) -> contextlib.AbstractContextManager:
    """A context in which the networks compute at `precision` (fp32: nothing changes; auto: as resolved)."""
    if resolve_precision(precision, device) == "fp32":
        return contextlib.nullcontext()
    device = torch.device(device)
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
