"""Floor plans of scenes trained elsewhere, from what a client sends: an occupancy grid (cells,
metres per cell, the origin's position) or an image with its bounds.

Both become the layers the dashboard's top-down maps draw for our own scenes (maps.py): free
space and walls as rectangles in metres, one per run of equal cells along a row, so an episode
of a real Replica or Matterport3D scene is drawn on its plan like one of ours.
"""

from __future__ import annotations

import base64
import binascii
import io
import math
from typing import Any

import numpy as np

from trainer.sim import topdown

from .ingest import IngestError

MAX_CELLS = 1024 * 1024  # a 1,024 x 1,024 grid: a 50 m house at 5 cm
MAX_IMAGE_PIXELS = 4096 * 4096
MAX_RECTANGLES = 100_000  # drawn as a map: a 50 m house at 5 cm has a few thousand


def _css(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def _rects(mask: np.ndarray, x0: float, y0: float, cell: float) -> list[tuple[float, ...]]:
    """Rectangles covering the True cells: row r spans y0 + r cell .. y0 + (r + 1) cell."""
    out = []
    for r, row in enumerate(mask):
        padded = np.concatenate([[False], row, [False]])
        edges = np.flatnonzero(padded[1:] != padded[:-1])
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            out.append((x0 + start * cell, y0 + r * cell, x0 + stop * cell, y0 + (r + 1) * cell))
    return out


def _plan(scene_id: str, occupied: np.ndarray, x0: float, y0: float, cell: float) -> dict:
    rows, cols = occupied.shape
    # A rectangle per run of equal cells: a noisy plan (a checkerboard) would be one per cell,
    # megabytes of JSON every map load draws.
    runs = int(np.count_nonzero(occupied[:, 1:] != occupied[:, :-1])) + rows
    if runs > MAX_RECTANGLES:
        raise IngestError([f"floor_plan: {runs:,} runs of equal cells along its rows, at most "
                           f"{MAX_RECTANGLES:,} (threshold or downsample it)"])  # fmt: skip
    colours = {"outside": topdown.OUTSIDE, **topdown.LAYER_COLOURS}
    return {
        "scene_id": scene_id,
        "bounds": (x0, y0, x0 + cols * cell, y0 + rows * cell),
        "free": _rects(~occupied, x0, y0, cell),
        "walls": _rects(occupied, x0, y0, cell),
        "furniture": [],
        "doors": [],
        "colours": {k: _css(v) for k, v in colours.items()},
    }


def _finite(values, n: int, what: str) -> list[float]:
    ok = isinstance(values, list | tuple) and len(values) == n
    if not ok or not all(
        isinstance(v, int | float) and not isinstance(v, bool) and abs(v) < 1e9 and math.isfinite(v)
        for v in values
    ):
        raise IngestError([f"floor_plan: {what} must be {n} finite numbers"])
    return [float(v) for v in values]


def from_client(scene_id: str, plan: dict[str, Any]) -> dict:
    """A floor plan (maps.py's layers) from ``{"grid": rows of 0/1 (1: occupied), "cell":
    metres, "origin": [x, y]}`` or ``{"image": base64 PNG/JPEG (dark: occupied), "bounds":
    [x0, y0, x1, y1]}``; row 0 is the plan's lowest y. IngestError naming what is wrong."""
    if not isinstance(plan, dict) or ("grid" in plan) == ("image" in plan):
        raise IngestError(
            ["floor_plan: give either grid (with cell, origin) or image (with bounds)"]
        )
    if "grid" in plan:
        grid = plan["grid"]
        if not isinstance(grid, list) or not grid or not all(isinstance(r, list) for r in grid):
            raise IngestError(["floor_plan: grid must be a list of rows of 0 and 1"])
        if len({len(r) for r in grid}) != 1 or len(grid) * len(grid[0]) > MAX_CELLS:
            raise IngestError(
                [f"floor_plan: grid rows must be equally long, {MAX_CELLS:,} cells at most"]
            )
        try:
            occupied = np.asarray(grid, dtype=np.float64) > 0.5
        except (TypeError, ValueError, OverflowError):
            raise IngestError(
                ["floor_plan: grid cells must be numbers (0 free, 1 occupied)"]
            ) from None
        (cell,) = _finite([plan.get("cell")], 1, "cell")
        if cell <= 0:
            raise IngestError(["floor_plan: cell must be positive metres"])
        x0, y0 = _finite(plan.get("origin", [0, 0]), 2, "origin")
        return _plan(scene_id, occupied, x0, y0, cell)
    x0, y0, x1, y1 = _finite(plan.get("bounds"), 4, "bounds")
    if not (x1 > x0 and y1 > y0):
        raise IngestError(["floor_plan: bounds must be [x0, y0, x1, y1] with x1 > x0, y1 > y0"])
    from PIL import Image

    try:
        data = base64.b64decode(plan["image"], validate=True)
        with Image.open(io.BytesIO(data)) as img:
            if img.width * img.height > MAX_IMAGE_PIXELS:
                raise IngestError([f"floor_plan: image of {img.width} x {img.height} pixels, "
                                   f"at most {MAX_IMAGE_PIXELS:,}"])  # fmt: skip
            grey = np.asarray(img.convert("L"), dtype=np.uint8)
    except (binascii.Error, TypeError, ValueError, OSError) as exc:
        raise IngestError([f"floor_plan: image is not a base64 PNG or JPEG ({exc})"]) from None
    rows, cols = grey.shape
    cell = min((x1 - x0) / cols, (y1 - y0) / rows)
    # An image's first row is its top: the plan's largest y.
    return _plan(scene_id, grey[::-1] < 128, x0, y0, cell)
