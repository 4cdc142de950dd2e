"""Cameras: depth against an independent ray/box oracle, the z-buffer convention, RGB."""

import numpy as np
import pytest

from trainer.sim.floorplan import Box, custom_plan
from trainer.sim.mesh import build_mesh
from trainer.sim.render import CAMERA_HEIGHT, IMAGE_SIZE, MAX_DEPTH, Renderer, camera_rays

W, D, H = 6.0, 4.0, 2.7


@pytest.fixture(scope="module")
def room():
    plan = custom_plan([(0, 0, 12, 8)], grid=0.5, height=H)
    table = Box(3.5, 2.5, 0.0, 4.5, 3.2, 0.75, 0, 0)
    plan = type(plan)(**{**plan.__dict__, "boxes": (table,)})
    return plan, Renderer(build_mesh(plan))


def slab_depth(origin: np.ndarray, rays: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Nearest hit distance along each ray with axis-aligned boxes (numpy slab method)."""
    inv = 1.0 / np.where(np.abs(rays) < 1e-12, 1e-12, rays)
    t0 = (boxes[None, :, 0:3] - origin) * inv[:, None, :]
    t1 = (boxes[None, :, 3:6] - origin) * inv[:, None, :]
    near = np.minimum(t0, t1).max(axis=2)
    far = np.maximum(t0, t1).min(axis=2)
    hit = (far >= near) & (far > 0)
    t = np.where(hit, np.where(near > 0, near, far), np.inf)
    return t.min(axis=1)


def room_boxes(plan) -> np.ndarray:
    h = plan.wall_thickness / 2
    big = 50.0
    boxes = [
        (-big, -big, -1.0, big, big, 0.0),  # floor
        (-big, -big, H, big, big, H + 1.0),  # ceiling
        (-1.0, -big, 0, h, big, H),  # walls (inner faces at +-t/2 of the outline)
        (W - h, -big, 0, W + 1.0, big, H),
        (-big, -1.0, 0, big, h, H),
        (-big, D - h, 0, big, D + 1.0, H),
    ]
    boxes += [(b.x0, b.y0, b.z0, b.x1, b.y1, b.z1) for b in plan.boxes]
    return np.array(boxes)


@pytest.mark.parametrize(
    "xy,heading", [((1.25, 1.25), 0), ((2.0, 3.0), 3), ((5.0, 1.0), 1), ((3.0, 0.8), 0)]
)
def test_depth_matches_a_ray_box_oracle(room, xy, heading):
    plan, renderer = room
    depth, _ = renderer.render(np.array([xy]), np.array([heading]), rgb=False)
    origin = np.array([xy[0], xy[1], CAMERA_HEIGHT])
    rays = camera_rays(heading)
    expected = np.clip(slab_depth(origin, rays, room_boxes(plan)), 0, MAX_DEPTH) / MAX_DEPTH
    err = np.abs(depth.reshape(-1) - expected)
    assert np.quantile(err, 0.995) < 1e-4  # all but a few pixels on silhouette edges
    assert depth.shape == (1, IMAGE_SIZE, IMAGE_SIZE, 1) and depth.dtype == np.float32


def test_depth_is_distance_along_the_optical_axis(room):
    _, renderer = room
    # Facing the +y wall from y = 1.25: inner face at D - t/2, a plane perpendicular to the axis.
    depth, _ = renderer.render(np.array([[1.25, 1.25]]), np.array([0]), rgb=False)
    row = depth[0, IMAGE_SIZE // 2 - 4, 40:88, 0]  # central pixels at about camera height: wall
    assert np.allclose(row, (D - 0.05 - 1.25) / MAX_DEPTH, atol=1e-5)
    # Bottom row looks down at the floor: z-depth = camera height / tan(pixel angle).
    v = (1 - 1 / IMAGE_SIZE) * 1.0
    assert depth[0, -1, IMAGE_SIZE // 2, 0] == pytest.approx(
        CAMERA_HEIGHT / v / MAX_DEPTH, rel=1e-4
    )


def test_rgb_views_are_textured_and_depend_on_heading(room):
    _, renderer = room
    pos = np.repeat([[2.0, 1.5]], 4, axis=0)
    depth, rgb = renderer.render(pos, np.arange(4))
    assert rgb.shape == (4, IMAGE_SIZE, IMAGE_SIZE, 3) and rgb.dtype == np.uint8
    assert rgb.std() > 10  # shading and texture, not a flat colour
    assert not np.array_equal(rgb[0], rgb[1]) and not np.array_equal(depth[0], depth[2])
