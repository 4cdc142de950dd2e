"""Sweeps: a base config, a grid over config fields and a number of seeds -> the run configs."""

from __future__ import annotations

import itertools
import json
from typing import Any

from trainer.config import ConfigError, RunConfig, make_config

MAX_RUNS = 1000  # a typo in a grid should not queue a million runs


def parse_sweep(items: list[str]) -> dict[str, list[Any]]:
    """``--sweep key=v1,v2`` options -> {key: [v1, v2]} (values read as JSON when they parse)."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or not raw:
            raise ConfigError(f"--sweep {item!r}: expected key=v1,v2,...")
        if key not in RunConfig.model_fields:
            raise ConfigError(f"--sweep {key}: unknown field (see `avnav presets --fields`)")
        values = []
        for v in raw.split(","):
            try:
                values.append(json.loads(v))
            except json.JSONDecodeError:
                values.append(v)
        grid[key] = values
    return grid


def base_config(preset: str | None, fields: dict[str, Any]) -> dict[str, Any]:
    """A preset's config with ``fields`` on top (validated when expanded); no preset: fields."""
    if preset is None:
        return dict(fields)
    from trainer.presets import PRESETS

    if preset not in PRESETS:
        raise ConfigError(
            f"preset {preset!r} is unknown; `avnav presets` lists them",
            [("preset", f"{preset!r} is not a known preset")],
        )
    return {**PRESETS[preset]["config"], **fields}


def expand(base: dict[str, Any], grid: dict[str, list[Any]], seeds: int = 1) -> list[RunConfig]:
    """Every combination of the grid, times ``seeds`` seeds (base seed, +1, ...), validated."""
    if seeds < 1:
        raise ConfigError(f"seeds: {seeds} must be at least 1")
    for key, values in grid.items():
        if key not in RunConfig.model_fields:
            raise ConfigError(f"sweep.{key}: unknown field", [(f"grid.{key}", "unknown field")])
        if not isinstance(values, list) or not values:
            raise ConfigError(
                f"sweep.{key}: needs a non-empty list of values",
                [(f"grid.{key}", "needs a non-empty list of values")],
            )
    if "seed" in grid and seeds > 1:
        raise ConfigError("sweep.seed and seeds > 1 both set the seed; use one of them")
    count = count_runs(grid, seeds)
    if count > MAX_RUNS:
        raise ConfigError(
            f"the sweep would queue {count} runs; the maximum is {MAX_RUNS}",
            [("grid", f"{count} runs; the maximum is {MAX_RUNS}")],
        )
    keys = list(grid)
    base_seed = int(base.get("seed", 0))
    configs = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        for s in range(seeds):
            overrides = dict(zip(keys, combo, strict=True))
            if "seed" not in overrides:
                overrides["seed"] = base_seed + s
            configs.append(make_config(base, **overrides))
    return configs


def count_runs(grid: dict[str, list[Any]], seeds: int) -> int:
    n = seeds
    for values in grid.values():
        n *= len(values)
    return n
