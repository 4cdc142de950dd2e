"""Triangle mesh of a floor plan, with a material and a room per face.

Floors, ceilings, both faces of every wall (door headers and jambs included) and the visible
faces of furniture boxes. Faces that only the outside world would see are left out. In noisy
(Matterport-like) plans the walls are subdivided and their vertices jittered a centimetre or so,
like the uneven surfaces of a reconstructed scan.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .floorplan import FloorPlan, Wall
from .materials import colour_table

WALL_JITTER = 0.012  # m, standard deviation of the noisy-wall displacement
_NOISE_CELL = 0.5  # m, size of the jittered wall patches


class _Builder:
    def __init__(self, rng: np.random.Generator | None):
        self.vertices: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.material: list[int] = []
        self.room: list[int] = []
        self.count = 0
        self.rng = rng

    def quad(self, corners, material: int, room: int, normal=None) -> None:
        """Add a planar quad (4 corners in order); jittered along ``normal`` when noisy."""
        c = np.asarray(corners, dtype=np.float64)
        if self.rng is not None and normal is not None:
            u_len = np.linalg.norm(c[1] - c[0])
            v_len = np.linalg.norm(c[3] - c[0])
            nu = max(1, int(np.ceil(u_len / _NOISE_CELL)))
            nv = max(1, int(np.ceil(v_len / _NOISE_CELL)))
            s = np.linspace(0, 1, nu + 1)[:, None, None]
            t = np.linspace(0, 1, nv + 1)[None, :, None]
            grid = c[0] + s * (c[1] - c[0]) + t * (c[3] - c[0])
            jitter = self.rng.normal(0.0, WALL_JITTER, size=grid.shape[:2])
            grid = grid + jitter[..., None] * np.asarray(normal, dtype=np.float64)
            verts = grid.reshape(-1, 3)
            idx = np.arange(len(verts)).reshape(nu + 1, nv + 1)
            a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
            cc, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
            faces = np.concatenate([np.stack([a, b, cc], 1), np.stack([a, cc, d], 1)])
        else:
            verts = c
            faces = np.array([[0, 1, 2], [0, 2, 3]])
        self.vertices.append(verts)
        self.faces.append(faces + self.count)
        self.material += [material] * len(faces)
        self.room += [room] * len(faces)
        self.count += len(verts)

    def box(self, x0, y0, z0, x1, y1, z1, material: int, room: int) -> None:
        self.quad([(x0, y0, z1), (x1, y0, z1), (x1, y1, z1), (x0, y1, z1)], material, room)
        self.quad([(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)], material, room)
        self.quad([(x1, y1, z0), (x0, y1, z0), (x0, y1, z1), (x1, y1, z1)], material, room)
        self.quad([(x0, y1, z0), (x0, y0, z0), (x0, y0, z1), (x0, y1, z1)], material, room)
        self.quad([(x1, y0, z0), (x1, y1, z0), (x1, y1, z1), (x1, y0, z1)], material, room)


def _wall_face(b: _Builder, wall: Wall, offset: float, lo: float, hi: float, z0, z1, mat, room):
    """One face of a wall, parallel to it, ``offset`` from its centre line."""
    line = wall.line + offset
    normal = (np.sign(offset), 0.0, 0.0) if wall.vertical else (0.0, np.sign(offset), 0.0)
    if wall.vertical:
        corners = [(line, lo, z0), (line, hi, z0), (line, hi, z1), (line, lo, z1)]
    else:
        corners = [(lo, line, z0), (hi, line, z0), (hi, line, z1), (lo, line, z1)]
    b.quad(corners, mat, room, normal)


def build_mesh(plan: FloorPlan, rng: np.random.Generator | None = None) -> trimesh.Trimesh:
    """The scene mesh; ``rng`` (noisy plans only) jitters the walls."""
    b = _Builder(rng if plan.noisy else None)
    h, t = plan.height, plan.wall_thickness
    for k, r in enumerate(plan.rooms):
        b.quad([(r.x0, r.y0, 0), (r.x1, r.y0, 0), (r.x1, r.y1, 0), (r.x0, r.y1, 0)], r.floor, k)
        b.quad([(r.x0, r.y0, h), (r.x0, r.y1, h), (r.x1, r.y1, h), (r.x1, r.y0, h)], r.ceiling, k)

    def side_material(room: int) -> int:
        return plan.rooms[room].wall

    door_ends = {
        (d.vertical, round(d.line, 6), round(x, 6)) for d in plan.doors for x in (d.lo, d.hi)
    }
    for w in plan.walls:
        # Extend past the ends by half a thickness to close corners, except at a door jamb.
        lo_ext = 0.0 if (w.vertical, round(w.line, 6), round(w.lo, 6)) in door_ends else t / 2
        hi_ext = 0.0 if (w.vertical, round(w.line, 6), round(w.hi, 6)) in door_ends else t / 2
        for side, room in ((-1, w.rooms[0]), (1, w.rooms[1])):
            if room >= 0:
                _wall_face(
                    b,
                    w,
                    side * t / 2,
                    w.lo - lo_ext,
                    w.hi + hi_ext,
                    0.0,
                    h,
                    side_material(room),
                    room,
                )
    for d in plan.doors:
        wall = Wall(d.vertical, d.line, d.lo, d.hi, d.rooms)
        for side, room in ((-1, d.rooms[0]), (1, d.rooms[1])):
            _wall_face(
                b, wall, side * t / 2, d.lo, d.hi, plan.door_height, h, side_material(room), room
            )
        mat, room = side_material(d.rooms[0]), d.rooms[0]
        a0, a1 = d.line - t / 2, d.line + t / 2
        z = plan.door_height
        if d.vertical:
            b.quad([(a0, d.lo, z), (a0, d.hi, z), (a1, d.hi, z), (a1, d.lo, z)], mat, room)
            b.quad([(a0, d.lo, 0), (a1, d.lo, 0), (a1, d.lo, z), (a0, d.lo, z)], mat, room)
            b.quad([(a1, d.hi, 0), (a0, d.hi, 0), (a0, d.hi, z), (a1, d.hi, z)], mat, room)
        else:
            b.quad([(d.lo, a0, z), (d.hi, a0, z), (d.hi, a1, z), (d.lo, a1, z)], mat, room)
            b.quad([(d.lo, a1, 0), (d.lo, a0, 0), (d.lo, a0, z), (d.lo, a1, z)], mat, room)
            b.quad([(d.hi, a0, 0), (d.hi, a1, 0), (d.hi, a1, z), (d.hi, a0, z)], mat, room)
    for x in plan.boxes:
        b.box(x.x0, x.y0, x.z0, x.x1, x.y1, x.z1, x.material, x.room)

    material = np.array(b.material, dtype=np.int16)
    mesh = trimesh.Trimesh(
        vertices=np.concatenate(b.vertices),
        faces=np.concatenate(b.faces),
        face_colors=np.concatenate(
            [np.rint(colour_table()[material] * 255), np.full((len(material), 1), 255)], axis=1
        ).astype(np.uint8),
        process=False,
    )
    mesh.face_attributes["material"] = material
    mesh.face_attributes["room"] = np.array(b.room, dtype=np.int16)
    return mesh
