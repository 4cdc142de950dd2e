"""Binaural room impulse responses from a geometric model of a floor plan (docs/SIMULATOR.md).

Full ray tracing costs about a second per RIR on this hardware, so the model keeps the parts
that carry navigation cues and are cheap to compute:

* the main path: the direct sound when the source is in sight (1/d, delay d/c, air
  absorption); otherwise sound transmitted straight through the walls (per-octave
  transmission loss per wall) and sound diffracted around door jambs (shortest path over a
  visibility graph of the jambs, Kurze-Anderson loss per corner, arriving from the last corner);
* early reflections: image sources up to order 2 of the effective source (the source itself,
  or where its sound enters the listener's room) in the listener's room, floor and ceiling
  included, scaled by the surfaces' reflection coefficients;
* a late tail per octave band: exponential decay with the Eyring reverberation time of the
  listener's room, at the diffuse-field level 16 pi / R, reduced by the energy that passes each
  door on the way from the source's room (coupled-room theory: S_door / (A_room + S_door)),
  built up over the mixing time. It arrives from four horizontal directions fixed in the plan
  (the diagonals), each heard through the head shadow of that direction, so turning the head
  turns the tail with it (a 180 deg turn swaps the ears exactly); the two ears' noise of one
  direction has the interaural coherence sinc(k d) of a diffuse field. Early on the tail is
  directional: a share ``TAIL_DIRECTIONAL`` of its energy arrives from the main path's
  direction (the source, or the door its sound comes through), decaying with
  ``TAIL_DIRECTIONAL_TIME``; the rest, and all of it later, is isotropic;
* the head: per path, a Woodworth ITD and a spherical head-shadow filter (binaural.py).

Everything is deterministic: the tail noise is drawn from one bank per sampling rate, offset by
a hash of the scene's seed and the two positions.
"""

from __future__ import annotations

import threading
import zlib
from collections import OrderedDict
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.fft as sfft
from scipy.sparse.csgraph import shortest_path

from .binaural import (
    SPEED_OF_SOUND,
    head_frame,
    head_shadow,
    interaural_coherence,
    woodworth_itd,
)
from .floorplan import DOOR_HEIGHT, FloorPlan
from .materials import BANDS, WALL_TRANSMISSION_LOSS_DB, absorption_table

EAR_HEIGHT = 1.5  # m; SoundSpaces places sources and receivers 1.5 m above the floor
# Air absorption at 20 C / 50 % RH (ISO 9613-1), dB per metre per octave band.
AIR_DB_PER_M = np.array([0.0004, 0.0011, 0.0023, 0.0042, 0.0083, 0.022, 0.076])
MIN_DISTANCE = 0.3  # m; a source on the listener's own node is treated as 30 cm away
DIFFRACTION_CAP_DB = 25.0
CORNER_INSET = 0.01  # m; diffraction corners sit just inside the door opening
KERNEL = 512  # taps of each arrival's filter (see AcousticModel._render_paths)
_KERNEL_WINDOW = np.hanning(KERNEL + 1)[:KERNEL]
_EPS = 1e-9
RECENT_POSITIONS = 32  # (source, listener) pairs kept per scene: 16 agents turning, ~700 KB each
# The tail's directions: the plan's diagonals, so every heading has two on each side and
# a 90 deg turn maps the set onto itself.
TAIL_DIRECTIONS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]]) / np.sqrt(2)
# Early directionality: the share of tail energy from the main path's direction at the onset
# (same room: reflections cluster around the source; through a door: the sound floods in
# through it), decaying over the early part (the 80 ms of the C80 clarity index: e^-2 by then).
TAIL_DIRECTIONAL = {"same room": 0.5, "other room": 0.8}
TAIL_DIRECTIONAL_TIME = 0.04  # s


# --------------------------------------------------------------------------------------------
# Band filters


def band_masks(n: int, fs: int) -> np.ndarray:
    """Octave-band weights over the ``rfft`` bins of an ``n``-point signal, (7, n // 2 + 1).

    Smooth (cosine in log-frequency, a quarter octave either side of each crossover) and
    summing to exactly 1 at every bin, so per-band gains interpolate into a smooth response and
    band-split noise adds back up to the original.
    """
    return _band_masks(n, fs).copy()


@lru_cache(maxsize=32)
def _band_masks(n: int, fs: int) -> np.ndarray:
    f = np.maximum(sfft.rfftfreq(n, 1.0 / fs), 1e-3)
    edges = np.sqrt(BANDS[:-1] * BANDS[1:])
    low = []  # low-pass weight below each crossover
    for e in edges:
        x = np.clip((np.log2(f / e) + 0.25) / 0.5, 0.0, 1.0)
        low.append(np.cos(x * np.pi / 2) ** 2)
    low = np.array(low)
    masks = np.empty((len(BANDS), len(f)))
    masks[0] = low[0]
    masks[1:-1] = low[1:] - low[:-1]
    masks[-1] = 1.0 - low[-1]
    return masks


# --------------------------------------------------------------------------------------------
# 2-D geometry


def segments_cross(p: np.ndarray, q: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """For segments p->q (S, 2) and walls (W, 4), (S, W) bool: does the segment hit the wall?

    A proper crossing, or running along the wall over part of it (a path along a wall line
    between two openings is blocked). Touching a wall's end point does not count.
    """
    p, q = p[:, None, :], q[:, None, :]
    a, b = walls[None, :, 0:2], walls[None, :, 2:4]

    def cross(o, u, v):
        return (u[..., 0] - o[..., 0]) * (v[..., 1] - o[..., 1]) - (u[..., 1] - o[..., 1]) * (
            v[..., 0] - o[..., 0]
        )

    d1, d2 = cross(a, b, p), cross(a, b, q)
    d3, d4 = cross(p, q, a), cross(p, q, b)
    proper = (d1 * d2 < -_EPS) & (d3 * d4 < -_EPS)
    # Collinear overlap: both end points on the wall's line and the intervals overlap.
    col = (np.abs(d1) < _EPS) & (np.abs(d2) < _EPS)
    wall_dir = b - a
    length2 = (wall_dir**2).sum(-1)
    tp = ((p - a) * wall_dir).sum(-1) / length2
    tq = ((q - a) * wall_dir).sum(-1) / length2
    lo, hi = np.minimum(tp, tq), np.maximum(tp, tq)
    overlap = (np.minimum(hi, 1.0) - np.maximum(lo, 0.0)) * np.sqrt(length2) > 1e-6
    return proper | (col & overlap)


def kurze_anderson_db(delta: np.ndarray) -> np.ndarray:
    """Edge-diffraction loss (dB) for path-length detours ``delta`` (m), per band: (..., 7)."""
    n_fresnel = 2.0 * np.asarray(delta, dtype=np.float64)[..., None] * BANDS / SPEED_OF_SOUND
    x = np.sqrt(2 * np.pi * np.maximum(n_fresnel, 1e-12))
    return np.minimum(5.0 + 20.0 * np.log10(x / np.tanh(x)), DIFFRACTION_CAP_DB)


def air_gain(length: np.ndarray) -> np.ndarray:
    return 10.0 ** (-AIR_DB_PER_M * np.asarray(length, dtype=np.float64)[..., None] / 20.0)


# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RoomAcoustics:
    """Statistical acoustics of one rectangular room."""

    volume: float
    surface: float
    mean_absorption: np.ndarray  # (7,)
    absorption_area: np.ndarray  # (7,) m^2 (Sabine A, door openings count as fully absorbing)
    t60: np.ndarray  # (7,) s, Eyring with air absorption
    room_constant: np.ndarray  # (7,) m^2
    mixing_time: float  # s


def room_acoustics(plan: FloorPlan, k: int, door_area: float) -> RoomAcoustics:
    r = plan.rooms[k]
    alpha = absorption_table()
    w, d, h = r.x1 - r.x0, r.y1 - r.y0, plan.height
    areas = [w * d, w * d, 2 * (w + d) * h - door_area, door_area]
    absorb = [alpha[r.floor], alpha[r.ceiling], alpha[r.wall], np.ones(len(BANDS))]
    for b in plan.boxes:
        if b.room == k:
            bw, bd, bh = b.x1 - b.x0, b.y1 - b.y0, b.z1 - b.z0
            areas.append(bw * bd + 2 * (bw + bd) * bh)
            absorb.append(alpha[b.material])
    areas = np.array(areas)
    total_absorb = (areas[:, None] * np.array(absorb)).sum(axis=0)
    surface = float(areas.sum())
    volume = w * d * h
    mean = total_absorb / surface
    eyring = -np.log(1.0 - mean)
    air_m = AIR_DB_PER_M / (10 * np.log10(np.e))  # energy attenuation per metre
    t60 = 0.161 * volume / (surface * eyring + 4 * air_m * volume)
    return RoomAcoustics(
        volume=volume,
        surface=surface,
        mean_absorption=mean,
        absorption_area=total_absorb,
        t60=t60,
        room_constant=surface * eyring / (1.0 - mean),
        mixing_time=max(0.005, 1e-3 * np.sqrt(volume)),
    )


@dataclass
class Paths:
    """Discrete arrivals at the listener: total length (m), per-band gain, unit direction."""

    length: np.ndarray  # (P,)
    gain: np.ndarray  # (P, 7)
    direction: np.ndarray  # (P, 3), from the listener towards where the sound comes from
    kind: list[str]

    @property
    def first_arrival(self) -> float:
        return float(self.length.min()) / SPEED_OF_SOUND


class AcousticModel:
    """RIRs of one floor plan at sampling rate ``fs``; build once per scene, query many times."""

    def __init__(self, plan: FloorPlan, fs: int, seed: int = 0, length: int | None = None):
        self.plan = plan
        self.fs = fs
        self.length = length or fs
        self.walls = np.array([(*_wall_ends(w)[0], *_wall_ends(w)[1]) for w in plan.walls])
        self.transmission_loss = WALL_TRANSMISSION_LOSS_DB
        door_areas = np.zeros(len(plan.rooms))
        for door in plan.doors:
            for k in door.rooms:
                door_areas[k] += (door.hi - door.lo) * DOOR_HEIGHT
        self.rooms = [room_acoustics(plan, k, door_areas[k]) for k in range(len(plan.rooms))]
        self._door_area = np.array([(d.hi - d.lo) * DOOR_HEIGHT for d in plan.doors])
        self._room_paths = self._room_door_paths()
        self.corners = self._door_corners()
        self._corner_paths()
        self.seed = seed
        self._noise = diffuse_noise(fs, self.length)
        self._envelopes = [self._tail_envelope(r) for r in self.rooms]
        # The directional share's decay from the onset, computed once, not by an exp of the
        # whole tail on every first visit (with the float32 gains below: 8.6 -> 6.3 ms per
        # node at 44.1 kHz, docs/BENCHMARKS.md).
        t = np.arange(self.length) / (TAIL_DIRECTIONAL_TIME * fs)
        self._early_decay = np.exp(-t).astype(np.float32)
        # The arrivals and the diffuse tail do not depend on the heading, and an agent asks for
        # one heading at a time as it turns on a node: keep them for the last few positions.
        self._recent: OrderedDict[bytes, tuple] = OrderedDict()
        self._recent_lock = threading.Lock()

    # ---- precomputation --------------------------------------------------------------------

    def _door_corners(self) -> np.ndarray:
        pts = []
        for d in self.plan.doors:
            for along in (d.lo + CORNER_INSET, d.hi - CORNER_INSET):
                pts.append((d.line, along) if d.vertical else (along, d.line))
        return np.array(pts, dtype=np.float64).reshape(-1, 2)

    def _corner_paths(self) -> None:
        c = self.corners
        n = len(c)
        if n == 0:
            self._cc_dist = np.zeros((0, 0))
            self._cc_pred = np.zeros((0, 0), dtype=np.int64)
            return
        i, j = np.triu_indices(n, 1)
        blocked = self.line_of_sight(c[i], c[j]) > 0  # a wall between: no edge
        direct = np.linalg.norm(c[:, None] - c[None], axis=2)
        graph = direct.copy()
        graph[i[blocked], j[blocked]] = 0.0  # zero = no edge for csgraph
        graph[j[blocked], i[blocked]] = 0.0
        self._cc_dist, self._cc_pred = shortest_path(
            graph, directed=False, return_predecessors=True
        )

    def _room_door_paths(self) -> dict[tuple[int, int], list[tuple[int, int]]]:
        """Fewest-door route between every pair of rooms: list of (door index, room entered)."""
        n = len(self.plan.rooms)
        adj: dict[int, list[tuple[int, int]]] = {k: [] for k in range(n)}
        for di, d in enumerate(self.plan.doors):
            a, b = d.rooms
            adj[a].append((di, b))
            adj[b].append((di, a))
        routes = {}
        for s in range(n):
            routes[(s, s)] = []
            frontier = [s]
            while frontier:
                nxt = []
                for r in frontier:
                    for di, m in adj[r]:
                        if (s, m) not in routes:
                            routes[(s, m)] = routes[(s, r)] + [(di, m)]
                            nxt.append(m)
                frontier = nxt
        return routes

    def _tail_envelope(self, room: RoomAcoustics) -> tuple[np.ndarray, np.ndarray]:
        """Amplitude envelope per band from the onset, and its summed square (to normalise)."""
        t = np.arange(self.length) / self.fs
        build_up = np.sqrt(1.0 - np.exp(-t / room.mixing_time))
        env = build_up[None] * np.exp(-6.9078 * t[None] / room.t60[:, None])  # 60 dB amplitude
        return env.astype(np.float32), (env.astype(np.float64) ** 2).sum(axis=1)

    # ---- geometry --------------------------------------------------------------------------

    def line_of_sight(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Number of walls crossed by each segment p->q (0 = in sight), (S,) int."""
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
        if len(self.walls) == 0:
            return np.zeros(len(p), dtype=np.int64)
        return segments_cross(p, q, self.walls).sum(axis=1)

    def room_of(self, xy: np.ndarray) -> int:
        return self.plan.room_at(float(xy[0]), float(xy[1]))

    def _diffraction_route(self, src: np.ndarray, rcv: np.ndarray) -> list[int] | None:
        """Corner indices of the shortest path around the walls, or None."""
        c = self.corners
        if len(c) == 0:
            return None
        s_vis = self.line_of_sight(np.repeat(src[None], len(c), 0), c) == 0
        r_vis = self.line_of_sight(c, np.repeat(rcv[None], len(c), 0)) == 0
        if not s_vis.any() or not r_vis.any():
            return None
        ds = np.linalg.norm(c - src, axis=1)
        dr = np.linalg.norm(c - rcv, axis=1)
        total = ds[:, None] + self._cc_dist + dr[None, :]
        total[~s_vis] = np.inf
        total[:, ~r_vis] = np.inf
        i, j = np.unravel_index(np.argmin(total), total.shape)
        if not np.isfinite(total[i, j]):
            return None
        route = [int(j)]
        while route[-1] != i:
            route.append(int(self._cc_pred[i, route[-1]]))
        return route[::-1]

    def paths(self, src: np.ndarray, rcv: np.ndarray) -> tuple[Paths, tuple[int, int]]:
        """Discrete arrivals for a source and a listener (plan xy), and (source, listener) room.

        Reflections start from the effective source (position, distance already travelled,
        per-band gain so far): where the sound that reflects in the listener's room comes from.
        """
        src = np.asarray(src, dtype=np.float64)[:2]
        rcv = np.asarray(rcv, dtype=np.float64)[:2]
        lengths, gains, dirs, kinds = [], [], [], []

        def add(length, gain, toward, kind):
            v = np.append(np.asarray(toward, dtype=np.float64) - rcv, 0.0)
            norm = np.linalg.norm(v)
            dirs.append(v / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0]))
            lengths.append(length)
            gains.append(gain * air_gain(length) / max(length, MIN_DISTANCE))
            kinds.append(kind)

        distance = float(np.linalg.norm(src - rcv))
        walls_crossed = int(self.line_of_sight(src, rcv)[0])
        ones = np.ones(len(BANDS))
        r_room, s_room = self.room_of(rcv), self.room_of(src)
        effective = None
        if walls_crossed == 0:
            add(distance, ones, src, "direct")
            if r_room == s_room:
                effective = (src, 0.0, ones)
            else:
                entry = self._entry_point(src, rcv, r_room)
                if entry is not None:
                    effective = (entry, float(np.linalg.norm(entry - src)), ones)
        else:
            loss = 10.0 ** (-self.transmission_loss * walls_crossed / 20.0)
            add(distance, loss, src, "transmitted")
            route = self._diffraction_route(src, rcv)
            if route is not None:
                pts = np.concatenate([src[None], self.corners[route], rcv[None]])
                legs = np.linalg.norm(np.diff(pts, axis=0), axis=1)
                detour = legs[:-1] + legs[1:] - np.linalg.norm(pts[2:] - pts[:-2], axis=1)
                gain = 10.0 ** (-kurze_anderson_db(detour).sum(axis=0) / 20.0)
                total = float(legs.sum())
                add(total, gain, pts[-2], "diffracted")
                effective = (pts[-2], total - float(legs[-1]), gain)
        if effective is not None and r_room >= 0:
            self._add_images(effective, rcv, r_room, lengths, gains, dirs, kinds)
        return (
            Paths(np.array(lengths), np.array(gains), np.array(dirs), kinds),
            (s_room, r_room),
        )

    def _entry_point(self, src, rcv, room: int) -> np.ndarray | None:
        """Where the sight line from the source crosses into the listener's room."""
        r = self.plan.rooms[room]
        d = rcv - src
        ts = []
        for axis, lo, hi in ((0, r.x0, r.x1), (1, r.y0, r.y1)):
            if abs(d[axis]) > 1e-12:
                ts += [(lo - src[axis]) / d[axis], (hi - src[axis]) / d[axis]]
        inside = [t for t in ts if 0 <= t <= 1 and r.contains(*(src + t * d))]
        return src + min(inside) * d if inside else None

    def _add_images(self, effective, rcv, room, lengths, gains, dirs, kinds) -> None:
        """Image sources of order 1-2 of the effective source in the listener's room."""
        e, pre_length, pre_gain = effective
        r = self.plan.rooms[room]
        half = self.plan.wall_thickness / 2
        alpha = absorption_table()
        refl_wall = np.sqrt(1.0 - alpha[r.wall])
        surfaces = (
            (r.x0 + half, r.x1 - half, refl_wall, refl_wall),
            (r.y0 + half, r.y1 - half, refl_wall, refl_wall),
            (0.0, self.plan.height, np.sqrt(1.0 - alpha[r.floor]), np.sqrt(1.0 - alpha[r.ceiling])),
        )
        e3 = np.array([e[0], e[1], EAR_HEIGHT])
        r3 = np.array([rcv[0], rcv[1], EAR_HEIGHT])
        per_axis = []
        for axis, (lo, hi, refl_lo, refl_hi) in enumerate(surfaces):
            p = e3[axis]
            span = hi - lo
            on_lo, on_hi = abs(p - lo) < 0.03, abs(p - hi) < 0.03
            options = [(p, 0, np.ones(len(BANDS)))]
            if not on_lo:
                options.append((2 * lo - p, 1, refl_lo))
            if not on_hi:
                options.append((2 * hi - p, 1, refl_hi))
            if not (on_lo or on_hi):
                both = refl_lo * refl_hi
                options += [(p + 2 * span, 2, both), (p - 2 * span, 2, both)]
            per_axis.append(options)
        # Every combination of one option per axis, x slowest, with total order 1 or 2; all at
        # once in numpy (a loop over the up to 75 combinations cost most of ``paths``).
        combos = [(ox, oy, oz) for ox in per_axis[0] for oy in per_axis[1] for oz in per_axis[2]]
        combos = [c for c in combos if 1 <= sum(o[1] for o in c) <= 2]
        if not combos:
            return
        img = np.array([[o[0] for o in c] for c in combos])
        v = img - r3
        dist = np.linalg.norm(v, axis=1)
        length = pre_length + dist
        refl = np.array([c[0][2] * c[1][2] * c[2][2] for c in combos]) * pre_gain
        gain = refl * air_gain(length) / np.maximum(length, MIN_DISTANCE)[:, None]
        lengths.extend(length.tolist())
        gains.extend(gain)
        dirs.extend(v / np.maximum(dist, 1e-9)[:, None])
        kinds.extend(f"image{sum(o[1] for o in c)}" for c in combos)

    # ---- synthesis -------------------------------------------------------------------------

    def tail_level(self, s_room: int, r_room: int) -> np.ndarray:
        """Diffuse-field energy per band (relative to the direct sound at 1 m) at the listener."""
        room = self.rooms[r_room]
        energy = 16 * np.pi / room.room_constant
        for door, entered in self._room_paths.get((s_room, r_room), []):
            area = self._door_area[door]
            energy = energy * area / (self.rooms[entered].absorption_area + area)
        return energy

    def forget_recent(self) -> None:
        """Drop the kept arrivals and tails (benchmarks time first visits with this)."""
        with self._recent_lock:
            self._recent.clear()

    def rir(self, src, rcv, headings=(0, 1, 2, 3)) -> np.ndarray:
        """Binaural RIRs, (len(headings), 2 ears [left, right], length) float32."""
        src = np.asarray(src, dtype=np.float64)[:2]
        rcv = np.asarray(rcv, dtype=np.float64)[:2]
        key = src.tobytes() + rcv.tobytes()
        with self._recent_lock:  # the vector env computes missing observations in threads
            recent = self._recent.get(key)
            if recent is not None:
                self._recent.move_to_end(key)
        if recent is None:
            paths, (s_room, r_room) = self.paths(src, rcv)
            recent = paths, self._tail(src, rcv, s_room, r_room, paths)
            with self._recent_lock:
                self._recent[key] = recent
                if len(self._recent) > RECENT_POSITIONS:
                    self._recent.popitem(last=False)
        paths, tail = recent
        out = self._render_paths(paths, headings)
        if tail is not None:
            i0, near, far = tail
            for row, h in enumerate(headings):
                left_near = TAIL_DIRECTIONS @ head_frame(np.deg2rad(90.0 * h))[1][:2] > 0
                out[row, 0, i0:] += near[left_near].sum(axis=0) + far[~left_near].sum(axis=0)
                out[row, 1, i0:] += near[~left_near].sum(axis=0) + far[left_near].sum(axis=0)
        return out

    def _tail(self, src, rcv, s_room, r_room, paths: Paths):
        """The diffuse tail from onset sample i0, per tail direction as the ear on its side
        (near) and the other ear (far) hear it: (i0, near (4, n), far (4, n)), or None.

        Heading-independent: ``rir`` gives each ear the near signal of the directions on its
        side and the far signal of the others. Head-shadow gains are diffuse-field equalised
        (their mean square over the two sides is 1 per band), so an isotropic tail keeps the
        level 16 pi / R at each ear.
        """
        if r_room < 0 or s_room < 0:
            return None
        i0 = int(round(paths.first_arrival * self.fs))
        n = self.length - i0
        if n <= 0:
            return None
        env, env_energy = self._envelopes[r_room]
        amp = np.sqrt(self.tail_level(s_room, r_room) / env_energy)
        key = f"{self.seed}:{src[0]:.3f},{src[1]:.3f}:{rcv[0]:.3f},{rcv[1]:.3f}".encode()
        offset = zlib.crc32(key) % self.length
        noise = self._noise[:, :, :, offset + i0 : offset + self.length]  # (4, 2, 7, n)
        near_gain, far_gain = tail_head_gains()
        # Band gains scaled before they meet the (7, n) envelope, all in float32: one pass
        # over the envelope per ear instead of float64 products and their copies.
        bands = env[:, :n]
        near_amp = (near_gain * amp).astype(np.float32)[:, None]
        far_amp = (far_gain * amp).astype(np.float32)[:, None]
        near = np.einsum("bt,kbt->kt", near_amp * bands, noise[:, 0])
        far = np.einsum("bt,kbt->kt", far_amp * bands, noise[:, 1])
        weights = self._direction_weights(paths, s_room != r_room, n)
        return i0, near * weights, far * weights

    def _direction_weights(self, paths: Paths, through_door: bool, n: int) -> np.ndarray:
        """Amplitude weight of each tail direction over time, (4, n): energy shares summing to
        1, a decaying share of it in a cos^2 lobe toward the strongest non-reflected path."""
        main = [i for i, k in enumerate(paths.kind) if not k.startswith("image")]
        if not main:
            return np.full((len(TAIL_DIRECTIONS), n), 0.5, dtype=np.float32)
        strongest = main[int(np.argmax(paths.gain[main].mean(axis=1)))]
        toward = paths.direction[strongest][:2]
        norm = np.linalg.norm(toward)
        lobe = np.maximum(TAIL_DIRECTIONS @ (toward / norm), 0.0) ** 2 if norm > _EPS else None
        if lobe is None or lobe.sum() < _EPS:
            return np.full((len(TAIL_DIRECTIONS), n), 0.5, dtype=np.float32)
        lobe = (lobe / lobe.sum()).astype(np.float32)
        share = TAIL_DIRECTIONAL["other room" if through_door else "same room"]
        early = np.float32(share) * self._early_decay[:n]
        energy = (1.0 - early)[None] / len(TAIL_DIRECTIONS) + early[None] * lobe[:, None]
        return np.sqrt(energy)

    def _render_paths(self, paths: Paths, headings) -> np.ndarray:
        """Sum of all discrete arrivals through the head model, (H, 2, length).

        Each arrival is a short filter (KERNEL taps: its band gains, the head shadow of its
        direction and the fractional part of its delay, designed in the frequency domain and
        Hann-windowed) placed at the integer part of its delay. 512 taps resolve 86 Hz at
        44.1 kHz, the spectrogram's own bin width, at a fixed cost whatever the path lengths.
        """
        fs = self.fs
        keep = paths.length / SPEED_OF_SOUND * fs < self.length
        length, gain, direction = paths.length[keep], paths.gain[keep], paths.direction[keep]
        tau = length / SPEED_OF_SOUND
        f = sfft.rfftfreq(KERNEL, 1.0 / fs)
        magnitude = gain @ _band_masks(KERNEL, fs)  # (P, F): band gains interpolated smoothly
        h_count = len(headings)
        sines = np.stack([direction @ head_frame(np.deg2rad(90.0 * h))[1] for h in headings])
        sines = np.clip(sines, -1.0, 1.0)  # (H, P): sine of the lateral angle
        itd = woodworth_itd(np.arcsin(sines))
        delays = np.stack([tau - itd / 2, tau + itd / 2], axis=1) * fs  # (H, 2, P) samples
        angles = np.stack([np.arccos(sines), np.arccos(-sines)], axis=1)  # (H, 2, P)
        start = np.floor(delays).astype(np.int64)
        frac = delays - start
        half = KERNEL // 2
        phase = np.exp(-2j * np.pi * f * ((frac[..., None] + half) / fs))
        spectra = magnitude * head_shadow(f, angles) * phase  # (H, 2, P, F)
        kernels = (sfft.irfft(spectra, KERNEL, axis=-1) * _KERNEL_WINDOW).astype(np.float32)
        out = np.zeros((h_count, 2, self.length + KERNEL), dtype=np.float32)  # room to spill
        offset = start - half  # kernel centre on the arrival; pre-ringing before t = 0 is cut
        for hi in range(h_count):
            for ear in range(2):
                for p in range(kernels.shape[2]):
                    o = offset[hi, ear, p]
                    k = kernels[hi, ear, p]
                    if o < 0:
                        out[hi, ear, : KERNEL + o] += k[-o:]
                    else:
                        out[hi, ear, o : o + KERNEL] += k
        return out[:, :, : self.length]


@lru_cache(maxsize=4)
def diffuse_noise(fs: int, length: int) -> np.ndarray:
    """Band-split white noise for the tail, (4 directions, 2 ears [near, far], 7 bands,
    2 * length) float32, shared by every scene at this rate (offsets make each pair differ).

    Directions are independent; the two ears of one direction have the diffuse-field
    coherence sinc(k d) per band. Each band keeps the share of the power of unit white noise
    that falls in it, so a flat diffuse energy spectrum gives a flat tail.
    """
    rng = np.random.default_rng(20261215)
    n = 2 * length
    white = rng.standard_normal((len(TAIL_DIRECTIONS), 2, n))
    masks = _band_masks(n, fs)
    spec = sfft.rfft(white, axis=-1)
    bands = sfft.irfft(spec[:, :, None, :] * masks[None, None], n, axis=-1)  # (4, 2, 7, n)
    gamma = interaural_coherence(BANDS)[None, :, None]
    near = bands[:, 0]
    far = gamma * bands[:, 0] + np.sqrt(1 - gamma**2) * bands[:, 1]
    return np.stack([near, far], axis=1).astype(np.float32)


@lru_cache(maxsize=1)
def tail_head_gains() -> tuple[np.ndarray, np.ndarray]:
    """Head-shadow magnitude per band of a tail direction on the ear's side (near) and on the
    other side (far): every tail direction is 45 deg off the ear axis line, either way."""
    lateral = np.sqrt(0.5)
    near = np.abs(head_shadow(BANDS, np.arccos(lateral)))
    far = np.abs(head_shadow(BANDS, np.arccos(-lateral)))
    scale = np.sqrt((near**2 + far**2) / 2)  # diffuse-field equalisation
    return near / scale, far / scale


def _wall_ends(w) -> tuple[tuple[float, float], tuple[float, float]]:
    if w.vertical:
        return (w.line, w.lo), (w.line, w.hi)
    return (w.lo, w.line), (w.hi, w.line)
