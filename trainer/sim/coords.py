"""Conversions between the plan frame and habitat's frame used by SoundSpaces files.

Plan: x east, y north, z up (the mesh frame of ``points.txt``). Habitat: x, y up, z = -y_plan.
Rotation: heading k is 90 * k degrees about habitat's +y axis, stored as a quaternion
[x, y, z, w] = [0, sin(a / 2), 0, cos(a / 2)].
"""

from __future__ import annotations

import numpy as np

from .navgraph import heading_from_degrees


def plan_to_habitat(xy, height: float = 0.0) -> list[float]:
    return [float(xy[0]), float(height), float(-xy[1])]


def habitat_to_plan(position) -> np.ndarray:
    return np.array([float(position[0]), -float(position[2])])


def heading_to_quaternion(heading: int) -> list[float]:
    a = np.deg2rad(90.0 * heading)
    return [0.0, float(np.sin(a / 2)), 0.0, float(np.cos(a / 2))]


def quaternion_to_heading(q) -> int:
    """Heading of a rotation about +y given as [x, y, z, w]; other rotations are an error."""
    x, y, z, w = (float(v) for v in q)
    if abs(x) > 1e-3 or abs(z) > 1e-3:
        raise ValueError(f"start_rotation {list(q)} is not a rotation about the up axis")
    return heading_from_degrees(np.rad2deg(2 * np.arctan2(y, w)) % 360)
