"""Datasets: where scenes, impulse responses, views and episodes come from.

``dataset="replica-like" | "mp3d-like" | "tiny"`` are procedural families (generated from
seeds); ``"soundspaces:<root>"`` reads real SoundSpaces 1.0 data (soundspaces.py). The env only
talks to this interface, so both kinds behave the same way.
"""

from __future__ import annotations

import threading
import zlib
from pathlib import Path
from typing import Protocol

import numpy as np

from . import cache
from .acoustics import AcousticModel
from .episodes import (
    NUM_EPISODES,
    Episode,
    episodes_from_json,
    generate_episodes,
    read_json_gz,
    save_episodes,
)
from .families import Family, check_split, spectrogram_shape
from .render import Renderer
from .scene import Scene, load_scene
from .sounds import SoundBank


class Dataset(Protocol):
    name: str
    fs: int
    grid: float
    sounds: SoundBank

    def scene_ids(self, split: str) -> list[str]: ...
    def scene(self, scene_id: str) -> Scene: ...
    def rirs_at(
        self, scene_id: str, source: int, receivers: np.ndarray, headings: np.ndarray
    ) -> np.ndarray: ...
    def views_at(
        self, scene_id: str, nodes: np.ndarray, headings: np.ndarray, depth: bool, rgb: bool
    ) -> dict: ...
    def stored_views(self, scene_id: str, depth: bool, rgb: bool) -> dict | None: ...
    def require_views(self) -> None: ...
    def episodes(self, split: str, sounds: str) -> list[Episode] | None: ...
    def sound_names(self, split: str, sounds: str) -> tuple[str, ...]: ...

    @property
    def spectrogram_shape(self) -> tuple[int, int, int]: ...


def quantize_depth(depth: np.ndarray) -> np.ndarray:
    """Depth at float16 precision (0.5 mm at 1 m), as stored on disk by ``avnav sim prewarm``.

    Rounding every frame, cached or fresh, keeps observations identical whatever the cache holds.
    """
    return depth.astype(np.float16).astype(np.float32)


class ProceduralDataset:
    """A procedural scene family (families.py)."""

    def __init__(self, family: Family, sound_folder: str | Path | None = None):
        self.family = family
        self.name = family.name
        self.fs = family.fs
        self.grid = family.grid
        self.sounds = SoundBank(family.fs, sound_folder)
        self._scenes: dict[str, Scene] = {}
        self._acoustics: dict[str, AcousticModel] = {}
        self._renderers: dict[str, Renderer] = {}
        # Missing observations are computed in threads (observations.compute_missing): build
        # each scene's models once, not once per thread that needs it first.
        self._lock = threading.RLock()

    @property
    def spectrogram_shape(self) -> tuple[int, int, int]:
        return spectrogram_shape(self.fs)

    def scene_ids(self, split: str) -> list[str]:
        return [self.family.scene_id(i) for i in self.family.scene_indices(split)]

    def _index(self, scene_id: str) -> int:
        prefix = self.family.name + "-"
        if not scene_id.startswith(prefix) or not scene_id[len(prefix) :].isdigit():
            raise ValueError(f"scene {scene_id!r} is not a scene of {self.family.name}")
        return int(scene_id[len(prefix) :])

    def _once(self, built: dict, scene_id: str, build):
        """``built[scene_id]``, made by ``build()`` the first time, by one thread only."""
        if scene_id not in built:
            with self._lock:
                if scene_id not in built:
                    built[scene_id] = build()
        return built[scene_id]

    def scene(self, scene_id: str) -> Scene:
        return self._once(
            self._scenes, scene_id, lambda: load_scene(self.family, self._index(scene_id))
        )

    def acoustics(self, scene_id: str) -> AcousticModel:
        return self._once(
            self._acoustics,
            scene_id,
            lambda: AcousticModel(
                self.scene(scene_id).plan, self.fs, zlib.crc32(f"{scene_id}:acoustics".encode())
            ),
        )

    def rirs_at(
        self, scene_id: str, source: int, receivers: np.ndarray, headings: np.ndarray
    ) -> np.ndarray:
        """Binaural RIRs (K, 2 ears, fs) from ``source`` to receiver k facing heading k."""
        model = self.acoustics(scene_id)
        pos = self.scene(scene_id).graph.positions
        receivers, headings = np.asarray(receivers), np.asarray(headings)
        out = np.empty((len(receivers), 2, self.fs), dtype=np.float32)
        for r in np.unique(receivers):  # one geometry pass per receiver for all its headings
            rows = np.flatnonzero(receivers == r)
            out[rows] = model.rir(pos[source], pos[r], headings[rows].tolist())
        return out

    def rirs(self, scene_id: str, source: int, receivers: np.ndarray) -> np.ndarray:
        """RIRs for all four headings of each receiver: (R, 4, 2, fs)."""
        return all_headings(lambda n, h: self.rirs_at(scene_id, source, n, h), receivers)

    def views_at(
        self, scene_id: str, nodes: np.ndarray, headings: np.ndarray, depth: bool, rgb: bool
    ) -> dict:
        """Rendered views from node k facing heading k: depth (K, 128, 128, 1) float32 and/or
        rgb (K, 128, 128, 3) uint8."""
        renderer = self._once(
            self._renderers,
            scene_id,
            lambda: Renderer(self.scene(scene_id).mesh, self._index(scene_id)),
        )
        positions = self.scene(scene_id).graph.positions
        nodes, headings = np.asarray(nodes, dtype=np.int64), np.asarray(headings, dtype=np.int64)
        parts: dict[str, list[np.ndarray]] = {"depth": [], "rgb": []}
        # 64 images (1 M rays) per Embree call bound the temporary memory.
        for chunk in np.array_split(np.arange(len(nodes)), max(1, -(-len(nodes) // 64))):
            d, c = renderer.render(positions[nodes[chunk]], headings[chunk], rgb=rgb)
            if depth:
                parts["depth"].append(quantize_depth(d))
            if rgb:
                parts["rgb"].append(c)
        return {k: np.concatenate(v) for k, v in parts.items() if v}

    def views(self, scene_id: str, nodes: np.ndarray, depth: bool, rgb: bool) -> dict:
        """Views of all four headings of each node: (N, 4, 128, 128, C)."""
        return all_headings(lambda n, h: self.views_at(scene_id, n, h, depth, rgb), nodes)

    def require_views(self) -> None:
        """Procedural scenes can always be rendered."""

    def stored_views(self, scene_id: str, depth: bool, rgb: bool) -> dict | None:
        """All views written by ``avnav sim prewarm``, if every one asked for is there."""
        d = cache.scene_dir(scene_id)
        wanted = [k for k, on in (("depth", depth), ("rgb", rgb)) if on]
        if not wanted or not all((d / f"{k}.npy").exists() for k in wanted):
            return None
        out = {k: np.load(d / f"{k}.npy") for k in wanted}
        if "depth" in out:
            out["depth"] = out["depth"].astype(np.float32)
        return out

    def store_views(self, scene_id: str, depth: bool, rgb: bool) -> None:
        """Render every view of a scene and save it (depth as float16, exactly as served)."""
        nodes = np.arange(self.scene(scene_id).graph.num_nodes)
        views = self.views(scene_id, nodes, depth, rgb)
        d = cache.scene_dir(scene_id)
        if depth:
            cache.save_npy(d / "depth.npy", views["depth"].astype(np.float16))
        if rgb:
            cache.save_npy(d / "rgb.npy", views["rgb"])

    def sound_names(self, split: str, sounds: str) -> tuple[str, ...]:
        return self.sounds.names(split, sounds)

    def episodes(self, split: str, sounds: str) -> list[Episode] | None:
        """The fixed val/test episodes (generated once, then read from the cache).

        None for train: train episodes are sampled on the fly.
        """
        check_split(split)
        names = self.sound_names(split, sounds)
        if split == "train":
            return None
        tag = zlib.crc32("\n".join(names).encode())
        path = cache.cache_root() / "episodes" / self.name / f"{split}_{sounds}_{tag:08x}.json.gz"
        if path.exists():
            return episodes_from_json(read_json_gz(path), path, self.scene)
        seed = zlib.crc32(f"{self.name}:{split}:{sounds}:episodes".encode())
        scenes = [self.scene(s) for s in self.scene_ids(split)]
        episodes = generate_episodes(
            np.random.default_rng(seed), scenes, names, NUM_EPISODES[split]
        )
        save_episodes(path, episodes, {s.scene_id: s for s in scenes})
        return episodes


def all_headings(fetch, nodes: np.ndarray):
    """Call a per-(node, heading) fetch for every node x 4 headings; reshape to (N, 4, ...)."""
    nodes = np.asarray(nodes, dtype=np.int64)
    got = fetch(np.repeat(nodes, 4), np.tile(np.arange(4), len(nodes)))
    if isinstance(got, dict):
        return {k: v.reshape(len(nodes), 4, *v.shape[1:]) for k, v in got.items()}
    return got.reshape(len(nodes), 4, *got.shape[1:])
