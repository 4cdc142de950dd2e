"""Top-down maps: the scene seen from above with a path drawn on it.

Colours follow habitat 0.1.7 (free space grey, walls dark, outside white, start blue, goal red,
shortest path green); the agent's path goes from dark to light blue over time as in the CRFN
paper's figures. One function serves the demo, the Rerun recordings, the dashboard and the paper
figures.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

from .scene import Scene

OUTSIDE = (255, 255, 255)
FREE = (150, 150, 150)
OBSTACLE = (50, 50, 50)
DOOR = (205, 185, 150)  # the dashboard marks openings; the paper figures leave them free
# The colour of each layer of ``floor_plan`` (the PNG maps draw all but the doors).
LAYER_COLOURS = {"free": FREE, "walls": OBSTACLE, "furniture": OBSTACLE, "doors": DOOR}
START = (0, 0, 200)
GOAL = (200, 0, 0)
SHORTEST_PATH = (0, 200, 0)
PATH_DARK = (8, 36, 110)
PATH_LIGHT = (120, 200, 255)


def path_colours(n: int) -> np.ndarray:
    """``n`` colours from dark to light blue (uint8, (n, 3))."""
    t = np.linspace(0.0, 1.0, max(n, 1))[:, None]
    return np.rint((1 - t) * np.array(PATH_DARK) + t * np.array(PATH_LIGHT)).astype(np.uint8)


class MapFrame:
    """Pixel mapping of a scene: ``meters_per_pixel`` and a margin, y pointing up in the plan."""

    def __init__(self, scene: Scene, meters_per_pixel: float):
        x0, y0, x1, y1 = scene.bounds
        self.mpp = meters_per_pixel
        self.x0, self.y1 = x0, y1
        self.width = int(np.ceil((x1 - x0) / meters_per_pixel))
        self.height = int(np.ceil((y1 - y0) / meters_per_pixel))

    def to_pixel(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.stack([(xy[:, 0] - self.x0) / self.mpp, (self.y1 - xy[:, 1]) / self.mpp], axis=1)


def _fill_rect(draw: ImageDraw.ImageDraw, frame: MapFrame, rect, colour) -> None:
    x0, y0, x1, y1 = rect
    (px0, py1), (px1, py0) = frame.to_pixel(np.array([[x0, y0], [x1, y1]]))
    draw.rectangle([px0, py0, max(px0, px1 - 1), max(py0, py1 - 1)], fill=colour)


def floor_plan(scene: Scene) -> dict[str, list[tuple[float, float, float, float]]]:
    """What a map draws under a path, as rectangles (x0, y0, x1, y1) in metres, bottom to top:
    ``free`` (rooms and corridors), ``walls``, ``furniture``, ``doors`` (the openings in the
    walls). A scene read from SoundSpaces data has no plan (its mesh is not part of the
    download): each navigable node's grid cell is free, and there is nothing else."""
    plan = scene.plan
    if plan is None:
        g = scene.graph.grid / 2
        free = [(x - g, y - g, x + g, y + g) for x, y in scene.graph.positions.tolist()]
        return {"free": free, "walls": [], "furniture": [], "doors": []}
    t = plan.wall_thickness
    return {
        "free": [(r.x0, r.y0, r.x1, r.y1) for r in plan.rooms],
        "walls": [w.rect(t) for w in plan.walls],
        "furniture": [(b.x0, b.y0, b.x1, b.y1) for b in plan.boxes],
        "doors": [d.rect(t) for d in plan.doors],
    }


def scene_image(scene: Scene, meters_per_pixel: float = 0.05) -> tuple[Image.Image, MapFrame]:
    """The map without any path: rooms grey, walls and furniture dark, outside white."""
    frame = MapFrame(scene, meters_per_pixel)
    img = Image.new("RGB", (frame.width, frame.height), OUTSIDE)
    draw = ImageDraw.Draw(img)
    shapes = floor_plan(scene)
    for layer in ("free", "walls", "furniture"):
        for rect in shapes[layer]:
            _fill_rect(draw, frame, rect, LAYER_COLOURS[layer])
    return img, frame


def _polyline(draw, points: np.ndarray, colours, width: int) -> None:
    for k in range(len(points) - 1):
        c = tuple(int(v) for v in (colours[k] if len(colours) > 1 else colours[0]))
        draw.line([tuple(points[k]), tuple(points[k + 1])], fill=c, width=width)


def _dot(draw, p: np.ndarray, radius: float, colour) -> None:
    draw.ellipse([p[0] - radius, p[1] - radius, p[0] + radius, p[1] + radius], fill=colour)


def top_down_map(
    scene: Scene,
    trajectory: Sequence | np.ndarray | None = None,
    shortest_path: Sequence | np.ndarray | None = None,
    start: Sequence[float] | None = None,
    goal: Sequence[float] | None = None,
    meters_per_pixel: float | None = None,
) -> np.ndarray:
    """An RGB image (H, W, 3) uint8 of the scene with an episode drawn on it.

    ``trajectory``: the agent's positions over time, (T, 2) or (T, 3) rows of (x, y[, heading]);
    drawn dark -> light blue. ``shortest_path``: (K, 2) positions, drawn green under it.
    ``start``/``goal``: (x, y), drawn as blue and red dots (default: the ends of the paths).
    ``meters_per_pixel`` defaults to a scale that makes the longer side 512 pixels.
    """
    if meters_per_pixel is None:
        x0, y0, x1, y1 = scene.bounds
        meters_per_pixel = max(x1 - x0, y1 - y0) / 512
    img, frame = scene_image(scene, meters_per_pixel)
    draw = ImageDraw.Draw(img)
    width = max(2, int(round(0.08 / meters_per_pixel)))
    traj = None if trajectory is None else np.asarray(trajectory, dtype=np.float64)[:, :2]
    best = None if shortest_path is None else np.asarray(shortest_path, dtype=np.float64)[:, :2]
    if best is not None and len(best):
        _polyline(draw, frame.to_pixel(best), [SHORTEST_PATH], width + 4)
    if traj is not None and len(traj):
        # Drop repeats (turns, collisions) so the colour ramp follows the distance walked.
        keep = np.ones(len(traj), dtype=bool)
        keep[1:] = np.any(np.abs(np.diff(traj, axis=0)) > 1e-9, axis=1)
        pts = frame.to_pixel(traj[keep])
        _polyline(draw, pts, path_colours(len(pts) - 1), width)
    if start is None and traj is not None and len(traj):
        start = traj[0]
    if goal is None and best is not None and len(best):
        goal = best[-1]
    radius = max(3.0, 0.15 / meters_per_pixel)
    if start is not None:
        _dot(draw, frame.to_pixel(start)[0], radius, START)
    if goal is not None:
        _dot(draw, frame.to_pixel(goal)[0], radius, GOAL)
    return np.asarray(img)


def save_png(image: np.ndarray, path) -> None:
    Image.fromarray(np.asarray(image, dtype=np.uint8)).save(path)
