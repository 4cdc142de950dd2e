"""A scene's floor plan for the dashboard's top-down maps: rectangles in metres, plus colours.

The same shapes and colours as the paper figures and Rerun recordings (``trainer.sim.topdown``),
drawn by the browser as SVG under an episode's paths, so that walls, doors and furniture are
seen where the agent turned back.
"""

from __future__ import annotations

import functools

SPLITS = ("train", "val", "test")


def _css(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


@functools.lru_cache(maxsize=64)
def scene_plan(dataset: str, scene_id: str) -> dict:
    """``bounds`` (x0, y0, x1, y1), the layers of ``topdown.floor_plan`` and their ``colours``.
    KeyError when the dataset has no such scene (or its data is not on this machine)."""
    from trainer.sim import resolve_dataset, topdown

    try:
        data = resolve_dataset(dataset)
        if not any(scene_id in data.scene_ids(split) for split in SPLITS):
            raise ValueError(f"scene {scene_id!r} is not a scene of {dataset}")
        scene = data.scene(scene_id)
    except (ValueError, OSError) as exc:
        raise KeyError(str(exc)) from None
    colours = {"outside": topdown.OUTSIDE, **topdown.LAYER_COLOURS}
    return {
        "scene_id": scene_id,
        "bounds": tuple(float(v) for v in scene.bounds),
        **topdown.floor_plan(scene),
        "colours": {k: _css(v) for k, v in colours.items()},
    }
