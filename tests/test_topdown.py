"""Top-down maps: habitat colours, the time ramp of the path, start and goal."""

import numpy as np

from trainer.sim.floorplan import custom_plan
from trainer.sim.scene import Scene, graph_from_plan
from trainer.sim.topdown import (
    FREE,
    GOAL,
    OBSTACLE,
    OUTSIDE,
    SHORTEST_PATH,
    START,
    path_colours,
    top_down_map,
)


def l_shaped_scene() -> Scene:
    # Two rooms in an L: the top-right corner of the bounding box is outside the house.
    plan = custom_plan([(0, 0, 12, 6), (0, 6, 6, 12)], doors=[(0, 1)], grid=0.5)
    return Scene("l-shape", graph_from_plan(plan), plan)


def colour_at(img, frame_mpp, x, y, height_m):
    return tuple(img[int((height_m - y) / frame_mpp), int(x / frame_mpp)])


def test_map_colours_and_path():
    scene = l_shaped_scene()
    mpp = 0.02
    traj = [(0.75, 0.75, 0), (0.75, 1.25, 0), (0.75, 1.75, 0), (1.25, 1.75, 270), (1.75, 1.75, 270)]
    best = np.array([(0.75, 0.75), (1.75, 0.75), (1.75, 1.75)])
    img = top_down_map(scene, traj, best, meters_per_pixel=mpp)
    assert img.shape == (300, 300, 3) and img.dtype == np.uint8
    assert colour_at(img, mpp, 5.0, 5.0, 6.0) == OUTSIDE  # outside the L
    assert colour_at(img, mpp, 2.2, 2.3, 6.0) == FREE
    assert colour_at(img, mpp, 3.0, 0.02, 6.0) == OBSTACLE  # the outer wall
    assert colour_at(img, mpp, 0.75, 0.75, 6.0) == START
    assert colour_at(img, mpp, 1.75, 1.75, 6.0) == GOAL
    assert colour_at(img, mpp, 1.75, 1.1, 6.0) == SHORTEST_PATH
    early = np.array(colour_at(img, mpp, 0.75, 1.15, 6.0), dtype=int)
    late = np.array(colour_at(img, mpp, 1.5, 1.75, 6.0), dtype=int)
    assert early[2] > early[0] and late[2] > late[0]  # blue
    assert late.sum() > early.sum() + 60  # dark -> light over time


def test_path_colours_ramp():
    c = path_colours(5)
    assert c.shape == (5, 3) and (np.diff(c.astype(int).sum(axis=1)) > 0).all()
