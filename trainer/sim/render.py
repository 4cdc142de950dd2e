"""Depth and RGB cameras by ray casting the scene mesh with Embree (docs/SIMULATOR.md).

128x128 pixels, 90 degree field of view, camera 1.25 m above the floor looking along the
heading. Depth is the distance along the optical axis (habitat's depth sensor), clipped to
[0, 10] m and divided by 10. RGB comes from per-material colours, a per-room tint, a cheap
procedural texture and head-light shading. Embree takes ~2-5 ms per image on one core.
"""

from __future__ import annotations

import numpy as np
import trimesh
from embreex import mesh_construction, rtcore_scene

from .materials import PLANKS, SPECKLE, TILES, colour_table, pattern_table

IMAGE_SIZE = 128
HFOV_DEGREES = 90.0
CAMERA_HEIGHT = 1.25  # m
MAX_DEPTH = 10.0  # m


def camera_rays(heading: int, size: int = IMAGE_SIZE) -> np.ndarray:
    """Ray directions (size*size, 3), row-major from the top-left pixel, forward component 1.

    With a unit forward component, Embree's hit distance *is* the z-buffer depth.
    """
    phi = np.deg2rad(90.0 * heading)
    forward = np.array([-np.sin(phi), np.cos(phi), 0.0])
    right = np.array([np.cos(phi), np.sin(phi), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    half = np.tan(np.deg2rad(HFOV_DEGREES) / 2)
    s = (2.0 * (np.arange(size) + 0.5) / size - 1.0) * half
    u, v = np.meshgrid(s, -s)  # v: +up at the top row
    return (forward + u[..., None] * right + v[..., None] * up).reshape(-1, 3)


def _hash01(*ints: np.ndarray) -> np.ndarray:
    """A cheap integer hash of lattice coordinates to [0, 1)."""
    h = np.zeros(np.broadcast(*ints).shape, dtype=np.uint32)
    for k, a in zip((73856093, 19349663, 83492791), ints, strict=False):
        h ^= (a.astype(np.int64) * k).astype(np.uint32)
    h ^= h >> np.uint32(13)
    h *= np.uint32(1274126177)
    h ^= h >> np.uint32(16)
    return (h & np.uint32(0xFFFF)).astype(np.float32) / 65536.0


class Renderer:
    """Renders views of one mesh; the mesh must carry ``face_attributes['material'|'room']``."""

    def __init__(self, mesh: trimesh.Trimesh, scene_seed: int = 0):
        self._scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(
            scene=self._scene,
            vertices=np.ascontiguousarray(mesh.vertices, dtype=np.float32),
            indices=np.ascontiguousarray(mesh.faces, dtype=np.int32),
        )
        self._material = np.asarray(mesh.face_attributes["material"], dtype=np.int64)
        room = np.asarray(mesh.face_attributes["room"], dtype=np.int64)
        # The same material looks a little different from room to room.
        tint = 0.88 + 0.24 * _hash01(room[:, None] + 7919 * scene_seed, np.arange(3)[None, :])
        self._face_colour = (colour_table()[self._material] * tint).astype(np.float32)
        self._pattern = pattern_table()[self._material]
        self._normal = np.asarray(mesh.face_normals, dtype=np.float32)
        self._rays = [camera_rays(k).astype(np.float32) for k in range(4)]

    def render(
        self, positions: np.ndarray, headings: np.ndarray, rgb: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Views from (B, 2) positions with (B,) headings.

        Returns depth (B, 128, 128, 1) float32 in [0, 1] and, if asked, rgb (B, 128, 128, 3) uint8.
        """
        positions = np.asarray(positions, dtype=np.float32).reshape(-1, 2)
        headings = np.asarray(headings, dtype=np.int64).reshape(-1)
        b, n = len(positions), IMAGE_SIZE * IMAGE_SIZE
        origins = np.empty((b * n, 3), dtype=np.float32)
        origins[:, :2] = np.repeat(positions, n, axis=0)
        origins[:, 2] = CAMERA_HEIGHT
        dirs = np.concatenate([self._rays[h] for h in headings])
        hit = self._scene.run(origins, dirs, output=1)
        tfar = np.where(hit["primID"] >= 0, hit["tfar"], np.inf)
        depth = (np.clip(tfar, 0.0, MAX_DEPTH) / MAX_DEPTH).astype(np.float32)
        depth = depth.reshape(b, IMAGE_SIZE, IMAGE_SIZE, 1)
        if not rgb:
            return depth, None
        return depth, self._shade(origins, dirs, tfar, hit["primID"]).reshape(
            b, IMAGE_SIZE, IMAGE_SIZE, 3
        )

    def _shade(self, origins, dirs, tfar, prim) -> np.ndarray:
        ok = prim >= 0
        face = np.where(ok, prim, 0)
        t = np.where(ok, tfar, 0.0)[:, None]
        p = origins + t * dirs
        colour = self._face_colour[face]
        normal = self._normal[face]
        pattern = self._pattern[face]
        # In-plane texture coordinates: the two axes most perpendicular to the face normal.
        axis = np.abs(normal).argmax(axis=1)
        u = np.where(axis == 0, p[:, 1], p[:, 0])
        v = np.where(axis == 2, p[:, 1], p[:, 2])
        tex = np.ones(len(p), dtype=np.float32)
        planks = pattern == PLANKS
        board = np.floor(u / 0.18).astype(np.int64)
        seam = (u / 0.18 - board) < 0.05
        tex = np.where(planks, (0.84 + 0.16 * _hash01(board, axis)) * np.where(seam, 0.8, 1.0), tex)
        tiles = pattern == TILES
        grout = ((u / 0.3) % 1.0 < 0.04) | ((v / 0.3) % 1.0 < 0.04)
        tex = np.where(tiles & grout, 0.72, tex)
        speckle = pattern == SPECKLE
        cell = np.floor(p * 25.0).astype(np.int64)
        noise = 0.95 + 0.1 * _hash01(cell[:, 0], cell[:, 1], cell[:, 2])
        tex = np.where(speckle, noise, tex)
        d_len = np.linalg.norm(dirs, axis=1)
        lambert = np.abs((normal * dirs).sum(axis=1)) / d_len
        dist = t[:, 0] * d_len
        light = (0.35 + 0.65 * lambert) / (1.0 + 0.05 * dist)
        rgb = colour * (tex * light)[:, None]
        rgb[~ok] = 0.0
        return np.clip(rgb * 255.0 + 0.5, 0, 255).astype(np.uint8)
