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


def test_floor_plan_layers_rooms_walls_and_the_door_in_a_gap():
    from trainer.sim.topdown import floor_plan

    scene = l_shaped_scene()  # rooms of 12 x 6 and 6 x 6 cells of 0.5 m, a door between
    shapes = floor_plan(scene)
    assert sorted(shapes["free"]) == [(0.0, 0.0, 6.0, 3.0), (0.0, 3.0, 3.0, 6.0)]
    assert shapes["furniture"] == [] and len(shapes["walls"]) >= 6
    (door,) = shapes["doors"]
    x0, y0, x1, y1 = door
    assert abs((y0 + y1) / 2 - 3.0) < 1e-9 and 0 < x0 < x1 < 3  # in the wall between the rooms
    cx = (x0 + x1) / 2

    def walls_at(x, y):
        return [w for w in shapes["walls"] if w[0] <= x <= w[2] and w[1] <= y <= w[3]]

    assert walls_at(cx, 3.0) == []  # an opening, not a wall
    assert walls_at(x0 - 0.2, 3.0) and walls_at(4.5, 3.0)  # wall beside it; the L's inner corner
    # The PNG map draws the same layers: the opening is free, the walls beside it dark.
    mpp = 0.02
    img = top_down_map(scene, meters_per_pixel=mpp)
    assert colour_at(img, mpp, cx, 3.0, 6.0) == FREE
    assert colour_at(img, mpp, x0 - 0.2, 3.0, 6.0) == OBSTACLE
    assert colour_at(img, mpp, 4.5, 3.0, 6.0) == OBSTACLE
