"""What the machine can do, read from it (never assumed), and the precision a run trains in.

bf16 autocast pays only where the hardware has bf16 matrix units: on CPUs with AMX or AVX-512
BF16 (Sapphire Rapids and later) it beats fp32, on AVX2-only CPUs (seen: AMD Zen 1) it is 8-10x
slower (docs/BENCHMARKS.md, "Training throughput"). ``precision="auto"`` picks from the flags.
"""

from __future__ import annotations

import functools
import platform

import torch

BF16_FLAGS = ("avx512_bf16", "amx_bf16")  # either makes bf16 matmuls native


@functools.cache
def first_core() -> dict[str, str]:
    """The first core's fields of Linux's /proc/cpuinfo (every core lists the same); empty
    where there is none."""
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if not line.strip():
                    break
                name, _, value = line.partition(":")
                fields.setdefault(name.strip(), value.strip())
    except OSError:
        pass
    return fields


def cpu_info() -> tuple[str, frozenset[str]]:
    """The CPU's model name and its feature flags."""
    fields = first_core()
    model = fields.get("model name") or platform.processor() or platform.machine()
    return model, frozenset(fields.get("flags", "").split())


def native_bf16(device: torch.device) -> bool:
    """Whether bf16 matmuls run natively on ``device``."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    return any(flag in cpu_info()[1] for flag in BF16_FLAGS)


def resolve_precision(asked: str, device: torch.device, saved: str | None = None) -> str:
    """The precision a run trains in: ``asked`` unless it is "auto"; then the one its
    checkpoint was trained in (``saved``: a run never changes precision half-way), else bf16
    where the hardware has it and fp32 elsewhere."""
    if asked != "auto":
        return asked
    if saved in ("fp32", "bf16"):
        return saved
    return "bf16" if native_bf16(device) else "fp32"
