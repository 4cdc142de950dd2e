"""Latency summaries as the benchmarks report them (docs/BENCHMARKS.md)."""

from __future__ import annotations

import numpy as np


def percentiles(seconds) -> dict[str, float]:
    """p50 and p95 in milliseconds of timings in seconds, and how many there were."""
    ms = 1000 * np.asarray(seconds, dtype=np.float64)
    return {"p50_ms": float(np.percentile(ms, 50)), "p95_ms": float(np.percentile(ms, 95)),
            "n": len(ms)}  # fmt: skip
