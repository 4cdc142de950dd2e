"""The machine a benchmark ran on, as every result names it (docs/BENCHMARKS.md).

Machines differ (seen: a 2-core AMD EPYC with AVX2 only, a 2-core Intel Xeon with AVX-512 and
AMX-BF16), and the vector units decide how fast the simulator and the networks run, so the
CPU's model and the flags that matter are read from the machine, never assumed.
"""

from __future__ import annotations

import json
import os
import platform

from trainer.hardware import cpu_info, first_core

FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")  # those torch/numpy use


def cpu_generation() -> str | None:
    """The CPU as "family F model M". VMs often name only the vendor's line ("AMD EPYC"), and
    family 23 model 1 (Zen 1, AVX2) and family 25 model 17 (Zen 4, AVX-512) run the same code
    at very different speeds."""
    fields = first_core()
    if "cpu family" not in fields or "model" not in fields:
        return None
    return f"family {fields['cpu family']} model {fields['model']}"


def describe() -> dict:
    model, flags = cpu_info()
    return {
        "cpu": model,
        "cpu_generation": cpu_generation(),
        "cores": os.cpu_count(),
        "cpu_flags": [f for f in FLAGS if f in flags],
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def save(result: dict, path: str | None) -> None:
    """Write a benchmark's result as JSON to ``path`` (its ``--json``); nothing when not given."""
    if path:
        with open(path, "w") as f:
            json.dump(result, f, indent=2)


def report(result: dict, path: str | None) -> None:
    """Print a benchmark's result as JSON and ``save`` it."""
    print(json.dumps(result, indent=2))
    save(result, path)
