"""The machine a benchmark ran on, as every result names it (docs/BENCHMARKS.md).

Machines differ (seen: a 2-core AMD EPYC with AVX2 only, a 2-core Intel Xeon with AVX-512 and
AMX-BF16), and the vector units decide how fast the simulator and the networks run, so the
CPU's model and the flags that matter are read from the machine, never assumed.
"""

from __future__ import annotations

import os
import platform

from trainer.hardware import cpu_info

FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")  # those torch/numpy use


def describe() -> dict:
    model, flags = cpu_info()
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "cpu_flags": [f for f in FLAGS if f in flags],
        "python": platform.python_version(),
        "platform": platform.platform(),
    }
