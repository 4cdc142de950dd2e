"""Procedural floor plans: rooms by binary space partitioning, doors, walls and furniture.

A plan lives on the family's navigation grid: rooms are rectangles of whole cells, walls run
along cell boundaries and nodes sit at cell centres, so a node is always ``grid / 2`` from a wall
and each door (about 0.9 m, centred on a cell) lets exactly one lattice edge through. Everything
is drawn from ``np.random.default_rng`` seeded by (family, index): same inputs, same plan.
"""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass

import numpy as np

from .families import Family
from .materials import (
    CEILING_MATERIALS,
    FLOOR_MATERIALS,
    FURNITURE_MATERIALS,
    MATERIAL_INDEX,
    WALL_MATERIALS,
)
from .navgraph import largest_component, lattice_edges

AGENT_RADIUS = 0.1  # m (SoundSpaces / habitat agent radius)
WALL_THICKNESS = 0.1  # m
DOOR_WIDTH = 0.9  # m
DOOR_HEIGHT = 2.1  # m; the wall above it (the header) goes up to the ceiling
DOOR_MARGIN = 0.05  # m of wall kept between a door jamb and a room corner

# Furniture kinds: footprint depth and length ranges (m), height range (m), whether it stands
# against a wall, and the materials it may be made of.
FURNITURE = (
    ("bed", (1.4, 1.8), (1.9, 2.1), (0.45, 0.6), True, ("fabric",)),
    ("sofa", (0.8, 1.0), (1.6, 2.4), (0.7, 0.9), True, ("fabric", "leather")),
    ("shelf", (0.3, 0.45), (0.8, 2.0), (1.6, 2.2), True, ("books", "wood")),
    ("cabinet", (0.4, 0.6), (0.6, 1.4), (0.8, 1.0), True, ("wood", "laminate-white")),
    ("desk", (0.6, 0.8), (1.0, 1.6), (0.72, 0.78), True, ("wood", "laminate-white")),
    ("table", (0.7, 1.0), (1.0, 1.8), (0.72, 0.78), False, ("wood", "laminate-white")),
    ("column", (0.3, 0.5), (0.3, 0.5), (1.0, 1.9), False, ("metal", "wood")),
)


@dataclass(frozen=True)
class Room:
    x0: float
    y0: float
    x1: float
    y1: float
    kind: str  # "room" or "corridor"
    floor: int  # material indices
    wall: int
    ceiling: int

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1


@dataclass(frozen=True)
class _Segment:
    """A piece of the wall grid on the line x = ``line`` (vertical) or y = ``line``, from ``lo``
    to ``hi``; ``rooms`` = (room on the low side, room on the high side), -1 outside."""

    vertical: bool
    line: float
    lo: float
    hi: float
    rooms: tuple[int, int]

    def rect(self, thickness: float) -> tuple[float, float, float, float]:
        """Its footprint in a wall ``thickness`` thick."""
        return _segment_rect(self.vertical, self.line, self.lo, self.hi, thickness)


@dataclass(frozen=True)
class Door(_Segment):
    """An opening in a wall."""


@dataclass(frozen=True)
class Wall(_Segment):
    """A solid wall piece."""


def _segment_rect(vertical, line, lo, hi, thickness) -> tuple[float, float, float, float]:
    h = thickness / 2
    if vertical:
        return (line - h, lo, line + h, hi)
    return (lo, line - h, hi, line + h)


@dataclass(frozen=True)
class Box:
    """An axis-aligned solid: furniture or clutter."""

    x0: float
    y0: float
    z0: float
    x1: float
    y1: float
    z1: float
    material: int
    room: int


@dataclass(frozen=True, eq=False)
class FloorPlan:
    scene_id: str
    grid: float
    width: float
    depth: float
    height: float  # ceiling height
    cells: np.ndarray  # (nx, ny) room index per grid cell, -1 outside
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    walls: tuple[Wall, ...]
    boxes: tuple[Box, ...]
    noisy: bool = False
    wall_thickness: float = WALL_THICKNESS
    door_height: float = DOOR_HEIGHT

    def room_at(self, x: float, y: float) -> int:
        """Room index of a point (-1 outside), by the cell it falls in."""
        i = int(np.clip(x // self.grid, 0, self.cells.shape[0] - 1))
        j = int(np.clip(y // self.grid, 0, self.cells.shape[1] - 1))
        return int(self.cells[i, j])

    def obstacle_rects(self) -> np.ndarray:
        """2-D footprints (x0, y0, x1, y1) of everything the agent cannot walk through."""
        rects = [w.rect(self.wall_thickness) for w in self.walls]
        rects += [(b.x0, b.y0, b.x1, b.y1) for b in self.boxes]
        return np.array(rects, dtype=np.float64).reshape(-1, 4)

    def to_dict(self) -> dict:
        return {
            "scene_id": self.scene_id,
            "grid": self.grid,
            "width": self.width,
            "depth": self.depth,
            "height": self.height,
            "cells": self.cells.tolist(),
            "rooms": [asdict(r) for r in self.rooms],
            "doors": [asdict(d) for d in self.doors],
            "walls": [asdict(w) for w in self.walls],
            "boxes": [asdict(b) for b in self.boxes],
            "noisy": self.noisy,
            "wall_thickness": self.wall_thickness,
            "door_height": self.door_height,
        }

    @classmethod
    def from_dict(cls, d: dict) -> FloorPlan:
        return cls(
            scene_id=d["scene_id"],
            grid=d["grid"],
            width=d["width"],
            depth=d["depth"],
            height=d["height"],
            cells=np.array(d["cells"], dtype=np.int16),
            rooms=tuple(Room(**r) for r in d["rooms"]),
            doors=tuple(Door(**{**x, "rooms": tuple(x["rooms"])}) for x in d["doors"]),
            walls=tuple(Wall(**{**x, "rooms": tuple(x["rooms"])}) for x in d["walls"]),
            boxes=tuple(Box(**b) for b in d["boxes"]),
            noisy=d["noisy"],
            wall_thickness=d["wall_thickness"],
            door_height=d["door_height"],
        )


# --------------------------------------------------------------------------------------------
# Walls from the cell grid


@dataclass(frozen=True)
class _Run:
    """A maximal stretch of cell boundary between the same two rooms."""

    vertical: bool
    line: float
    lo: float
    hi: float
    rooms: tuple[int, int]


def _boundary_runs(cells: np.ndarray, grid: float) -> list[_Run]:
    nx, ny = cells.shape
    padded = -np.ones((nx + 2, ny + 2), dtype=np.int64)
    padded[1:-1, 1:-1] = cells
    runs: list[_Run] = []
    for vertical in (True, False):
        # Boundary between cell (i-1, j) and (i, j) lies on x = i * grid (vertical wall).
        a = padded[:-1, 1:-1] if vertical else padded[1:-1, :-1]
        b = padded[1:, 1:-1] if vertical else padded[1:-1, 1:]
        if not vertical:
            a, b = a.T, b.T  # iterate lines y = j * grid, units along x
        for line in range(a.shape[0]):
            start = None
            for u in range(a.shape[1] + 1):
                pair = (int(a[line, u]), int(b[line, u])) if u < a.shape[1] else None
                wall = pair is not None and pair[0] != pair[1]
                if start is not None and (not wall or pair != start[1]):
                    runs.append(_Run(vertical, line * grid, start[0] * grid, u * grid, start[1]))
                    start = None
                if wall and start is None:
                    start = (u, pair)
    return runs


def _door_centres(run: _Run, grid: float) -> np.ndarray:
    """Cell-centre positions along a run where a door fits with a margin to the corners."""
    centres = np.arange(run.lo + grid / 2, run.hi, grid)
    half = DOOR_WIDTH / 2 + DOOR_MARGIN
    return centres[(centres - half >= run.lo - 1e-9) & (centres + half <= run.hi + 1e-9)]


def _cut_walls(runs: list[_Run], doors: list[Door]) -> list[Wall]:
    walls = []
    for run in runs:
        pieces = [(run.lo, run.hi)]
        for d in doors:
            if d.vertical != run.vertical or abs(d.line - run.line) > 1e-9:
                continue
            pieces = [
                p
                for lo, hi in pieces
                for p in ((lo, min(hi, d.lo)), (max(lo, d.hi), hi))
                if p[1] - p[0] > 1e-9
            ]
        walls += [Wall(run.vertical, run.line, lo, hi, run.rooms) for lo, hi in pieces]
    return walls


# --------------------------------------------------------------------------------------------
# Rooms


def _partition(rng: np.random.Generator, family: Family, nx: int, ny: int) -> list[tuple]:
    """Binary space partitioning of the footprint into (i0, j0, i1, j1, kind) cell rectangles."""
    m = family.min_room
    target = int(rng.integers(family.rooms[0], family.rooms[1] + 1))
    rects = [(0, 0, nx, ny, "room")]
    if target >= 3 and rng.random() < family.corridor_prob:
        # A 2-cell corridor between two wings, like the hallways of Matterport houses.
        i0, j0, i1, j1, _ = rects.pop()
        long_x = (i1 - i0) >= (j1 - j0)
        side = (i1 - i0) if long_x else (j1 - j0)
        if side >= 2 * m + 2:
            p = int(rng.integers(m, side - m - 2 + 1))
            if long_x:
                rects = [
                    (0, 0, p, ny, "room"),
                    (p, 0, p + 2, ny, "corridor"),
                    (p + 2, 0, nx, ny, "room"),
                ]
            else:
                rects = [
                    (0, 0, nx, p, "room"),
                    (0, p, nx, p + 2, "corridor"),
                    (0, p + 2, nx, ny, "room"),
                ]
        else:
            rects = [(i0, j0, i1, j1, "room")]
    while len(rects) < target:
        splittable = [r for r in rects if r[4] == "room" and max(r[2] - r[0], r[3] - r[1]) >= 2 * m]
        if not splittable:
            break
        areas = np.array([(r[2] - r[0]) * (r[3] - r[1]) for r in splittable], dtype=float)
        r = splittable[int(rng.choice(len(splittable), p=areas / areas.sum()))]
        rects.remove(r)
        i0, j0, i1, j1, kind = r
        w, h = i1 - i0, j1 - j0
        axes = [ax for ax, side in (("x", w), ("y", h)) if side >= 2 * m]
        ax = axes[0] if len(axes) == 1 else ("x" if rng.random() < w / (w + h) else "y")
        if ax == "x":
            p = i0 + int(rng.integers(m, w - m + 1))
            rects += [(i0, j0, p, j1, kind), (p, j0, i1, j1, kind)]
        else:
            p = j0 + int(rng.integers(m, h - m + 1))
            rects += [(i0, j0, i1, p, kind), (i0, p, i1, j1, kind)]
    return rects


def _door_capable_pairs(runs: list[_Run], grid: float) -> dict[tuple[int, int], list[_Run]]:
    pairs: dict[tuple[int, int], list[_Run]] = {}
    for run in runs:
        a, b = run.rooms
        if a >= 0 and b >= 0 and len(_door_centres(run, grid)):
            pairs.setdefault((min(a, b), max(a, b)), []).append(run)
    return pairs


def _connected(n: int, pairs) -> bool:
    seen, stack = {0}, [0]
    adj = {i: set() for i in range(n)}
    for a, b in pairs:
        adj[a].add(b)
        adj[b].add(a)
    while stack:
        for j in adj[stack.pop()] - seen:
            seen.add(j)
            stack.append(j)
    return len(seen) == n


def _paint(nx: int, ny: int, rects: list[tuple]) -> np.ndarray:
    cells = -np.ones((nx, ny), dtype=np.int16)
    for k, (i0, j0, i1, j1, _) in enumerate(rects):
        cells[i0:i1, j0:j1] = k
    return cells


def _drop_a_room(rng: np.random.Generator, rects: list[tuple], grid: float) -> list[tuple]:
    """Drop a room on the footprint edge (an L- or U-shaped home) if the rest stays connected."""
    nx = max(r[2] for r in rects)
    ny = max(r[3] for r in rects)
    order = rng.permutation(len(rects))
    for k in order:
        i0, j0, i1, j1, kind = rects[k]
        on_edge = i0 == 0 or j0 == 0 or i1 == nx or j1 == ny
        if kind != "room" or not on_edge:
            continue
        rest = [r for i, r in enumerate(rects) if i != k]
        cells = _paint(nx, ny, rest)
        if _connected(len(rest), _door_capable_pairs(_boundary_runs(cells, grid), grid)):
            return rest
    return rects


# --------------------------------------------------------------------------------------------
# Furniture


def _keep_clear(doors: list[Door], grid: float) -> np.ndarray:
    """Rectangles in front of and behind each door that furniture must leave free."""
    depth = max(0.9, 1.5 * grid)
    out = []
    for d in doors:
        lo, hi = d.lo - 0.2, d.hi + 0.2
        if d.vertical:
            out.append((d.line - depth, lo, d.line + depth, hi))
        else:
            out.append((lo, d.line - depth, hi, d.line + depth))
    return np.array(out, dtype=np.float64).reshape(-1, 4)


def _overlaps(rect: tuple, rects: np.ndarray, gap: float = 0.0) -> bool:
    if len(rects) == 0:
        return False
    x0, y0, x1, y1 = rect
    return bool(
        np.any(
            (rects[:, 0] < x1 + gap)
            & (rects[:, 2] > x0 - gap)
            & (rects[:, 1] < y1 + gap)
            & (rects[:, 3] > y0 - gap)
        )
    )


def _furniture_candidate(rng: np.random.Generator, room: Room, t: float, clutter: bool) -> tuple:
    """A random footprint (x0, y0, x1, y1, height, material) inside the room."""
    ix0, iy0, ix1, iy1 = room.x0 + t / 2, room.y0 + t / 2, room.x1 - t / 2, room.y1 - t / 2
    if clutter:
        sx, sy = rng.uniform(0.2, 0.5, size=2)
        height = rng.uniform(0.2, 1.2)
        material = str(rng.choice(FURNITURE_MATERIALS))
        x0 = rng.uniform(ix0, max(ix0, ix1 - sx))
        y0 = rng.uniform(iy0, max(iy0, iy1 - sy))
        return (x0, y0, x0 + sx, y0 + sy, height, material)
    _, depth_r, length_r, height_r, against_wall, materials = FURNITURE[
        int(rng.integers(len(FURNITURE)))
    ]
    depth, length, height = (rng.uniform(*r) for r in (depth_r, length_r, height_r))
    material = str(rng.choice(materials))
    if against_wall:
        side = int(rng.integers(4))  # 0 west, 1 east, 2 south, 3 north wall
        gap = rng.uniform(0.02, 0.08)
        if side < 2:
            sx, sy = depth, length
            x0 = ix0 + gap if side == 0 else ix1 - gap - sx
            y0 = rng.uniform(iy0, max(iy0, iy1 - sy))
        else:
            sx, sy = length, depth
            y0 = iy0 + gap if side == 2 else iy1 - gap - sy
            x0 = rng.uniform(ix0, max(ix0, ix1 - sx))
    else:
        sx, sy = (depth, length) if rng.random() < 0.5 else (length, depth)
        x0 = rng.uniform(ix0, max(ix0, ix1 - sx))
        y0 = rng.uniform(iy0, max(iy0, iy1 - sy))
    return (x0, y0, x0 + sx, y0 + sy, height, material)


def _furnish(
    rng: np.random.Generator,
    family: Family,
    cells: np.ndarray,
    rooms: list[Room],
    doors: list[Door],
    walls: list[Wall],
) -> list[Box]:
    """Place furniture and clutter, keeping doors clear and every free node reachable."""
    t = WALL_THICKNESS
    wall_rects = np.array([w.rect(t) for w in walls], dtype=np.float64).reshape(-1, 4)
    clear = _keep_clear(doors, family.grid)
    boxes: list[Box] = []
    room_nodes = _free_nodes_per_room(cells, family.grid, wall_rects, len(rooms))
    for k, room in enumerate(rooms):
        if room.kind != "room":
            continue
        area = (room.x1 - room.x0) * (room.y1 - room.y0)
        wanted = [False] * rng.poisson(family.furniture_density * area)
        wanted += [True] * rng.poisson(family.clutter_density * area)
        for clutter in wanted:
            for _attempt in range(8):
                x0, y0, x1, y1, height, material = _furniture_candidate(rng, room, t, clutter)
                if x1 > room.x1 - t / 2 or y1 > room.y1 - t / 2:
                    continue
                rect = (x0, y0, x1, y1)
                placed = np.array([(b.x0, b.y0, b.x1, b.y1) for b in boxes]).reshape(-1, 4)
                if _overlaps(rect, clear) or _overlaps(rect, placed, gap=0.05):
                    continue
                box = Box(x0, y0, 0.0, x1, y1, height, MATERIAL_INDEX[material], k)
                trial = np.concatenate([wall_rects, placed, np.array([rect])])
                per_room = _free_nodes_per_room(cells, family.grid, trial, len(rooms), True)
                if per_room is None:
                    continue  # it would cut some free space off from the rest
                # Leave at least half of each room walkable, so rooms stay rooms.
                if per_room[k] < 0.5 * room_nodes[k]:
                    continue
                boxes.append(box)
                break
    return boxes


def _free_nodes_per_room(
    cells: np.ndarray, grid: float, rects: np.ndarray, n_rooms: int, require_connected=False
) -> np.ndarray | None:
    ij, edges = lattice_edges(cells >= 0, grid, rects, AGENT_RADIUS)
    if require_connected and len(ij) and not largest_component(len(ij), edges).all():
        return None
    return np.bincount(cells[ij[:, 0], ij[:, 1]], minlength=n_rooms)


# --------------------------------------------------------------------------------------------


def scene_rng(family: str, index: int, purpose: str) -> np.random.Generator:
    """A generator seeded by (family, index, purpose), stable across Python runs."""
    return np.random.default_rng(zlib.crc32(f"{family}:{index}:{purpose}".encode()))


def generate_floor_plan(family: Family, index: int) -> FloorPlan:
    """The floor plan of scene ``index`` of ``family``; deterministic."""
    if not 0 <= index < family.num_scenes:
        raise ValueError(
            f"scene index {index} is outside 0..{family.num_scenes - 1} for {family.name}"
        )
    rng = scene_rng(family.name, index, "plan")
    g = family.grid
    nx, ny = (int(round(rng.uniform(*family.size) / g)) for _ in range(2))
    rects = _partition(rng, family, nx, ny)
    if len(rects) >= 3 and rng.random() < 0.35:
        rects = _drop_a_room(rng, rects, g)
    cells = _paint(nx, ny, rects)
    runs = _boundary_runs(cells, g)
    pairs = _door_capable_pairs(runs, g)

    rooms = []
    for i0, j0, i1, j1, kind in rects:
        floors = ("tile", "concrete") if kind == "corridor" else FLOOR_MATERIALS
        rooms.append(
            Room(
                i0 * g,
                j0 * g,
                i1 * g,
                j1 * g,
                kind,
                MATERIAL_INDEX[str(rng.choice(floors))],
                MATERIAL_INDEX[str(rng.choice(WALL_MATERIALS))],
                MATERIAL_INDEX[str(rng.choice(CEILING_MATERIALS))],
            )
        )

    # Doors: a random spanning tree over the rooms that can share a door, every room next to a
    # corridor opens onto it, and a few extra doors make loops.
    chosen: set[tuple[int, int]] = set()
    if len(rooms) > 1:
        if not _connected(len(rooms), pairs):
            raise RuntimeError(f"{family.scene_id(index)}: rooms cannot all be joined by doors")
        reached = {int(rng.integers(len(rooms)))}
        while len(reached) < len(rooms):
            frontier = sorted(p for p in pairs if (p[0] in reached) != (p[1] in reached))
            p = frontier[int(rng.integers(len(frontier)))]
            chosen.add(p)
            reached |= set(p)
        for p in sorted(pairs):
            is_corridor = "corridor" in (rooms[p[0]].kind, rooms[p[1]].kind)
            if p not in chosen and (is_corridor or rng.random() < 0.25):
                chosen.add(p)
    doors = []
    for p in sorted(chosen):
        run = pairs[p][int(rng.integers(len(pairs[p])))]
        centres = _door_centres(run, g)
        c = float(centres[int(rng.integers(len(centres)))])
        doors.append(
            Door(run.vertical, run.line, c - DOOR_WIDTH / 2, c + DOOR_WIDTH / 2, run.rooms)
        )
    walls = _cut_walls(runs, doors)
    boxes = _furnish(rng, family, cells, rooms, doors, walls)
    return FloorPlan(
        scene_id=family.scene_id(index),
        grid=g,
        width=nx * g,
        depth=ny * g,
        height=float(np.round(rng.uniform(*family.ceiling), 2)),
        cells=cells,
        rooms=tuple(rooms),
        doors=tuple(doors),
        walls=tuple(walls),
        boxes=tuple(boxes),
        noisy=family.noisy,
    )


def custom_plan(
    rooms: list[tuple[int, int, int, int]],
    doors: list[tuple[int, int]] = (),
    grid: float = 0.5,
    height: float = 2.7,
    floor: str = "wood-floor",
    wall: str = "plaster",
    ceiling: str = "ceiling-plaster",
    scene_id: str = "custom",
) -> FloorPlan:
    """A hand-made plan: rooms as (i0, j0, i1, j1) cell rectangles, doors as room-index pairs.

    Each door goes in the middle of the longest wall the two rooms share. No furniture. Used by
    the physics tests and handy for controlled experiments.
    """
    nx = max(r[2] for r in rooms)
    ny = max(r[3] for r in rooms)
    cells = _paint(nx, ny, [(*r, "room") for r in rooms])
    runs = _boundary_runs(cells, grid)
    pairs = _door_capable_pairs(runs, grid)
    placed = []
    for a, b in doors:
        key = (min(a, b), max(a, b))
        if key not in pairs:
            raise ValueError(f"rooms {a} and {b} share no wall long enough for a door")
        run = max(pairs[key], key=lambda r: r.hi - r.lo)
        centres = _door_centres(run, grid)
        c = float(centres[len(centres) // 2])
        placed.append(
            Door(run.vertical, run.line, c - DOOR_WIDTH / 2, c + DOOR_WIDTH / 2, run.rooms)
        )
    m = MATERIAL_INDEX
    return FloorPlan(
        scene_id=scene_id,
        grid=grid,
        width=nx * grid,
        depth=ny * grid,
        height=height,
        cells=cells,
        rooms=tuple(
            Room(
                r[0] * grid,
                r[1] * grid,
                r[2] * grid,
                r[3] * grid,
                "room",
                m[floor],
                m[wall],
                m[ceiling],
            )
            for r in rooms
        ),
        doors=tuple(placed),
        walls=tuple(_cut_walls(runs, placed)),
        boxes=(),
    )
