"""Real SoundSpaces 1.0 data: a reader (``dataset="soundspaces:<root>"``) and an exporter.

The layout under ``<root>`` (docs/SIMULATOR.md, SoundSpaces data)::

    metadata/<ds>/<scene>/points.txt          idx, x, y, z (tab-separated, mesh frame, z up)
    metadata/<ds>/<scene>/graph.pkl           networkx graph (a pickle: read only if allowed)
    binaural_rirs/<ds>/<scene>/<azimuth>/<receiver>_<source>.wav   float32 stereo
    sounds/1s_all/*.wav
    datasets/audionav/<ds>/v1/<split>/<split>.json.gz   (+ content/<scene>.json.gz)
    scene_observations/<ds>/<scene>.pkl       {(node, rotation): {"rgb", "depth"}} (a pickle)

with azimuth = (-rotation) mod 360. Python pickles can run arbitrary code when loaded, so the
reader never opens one unless ``allow_pickle=True``: without it the graph is rebuilt as the
4-neighbour lattice of ``points.txt`` (which may join points on both sides of a thin wall) and
only ``visual="none"`` is possible, since the views live in the observation pickles.
"""

from __future__ import annotations

import logging
import pickle
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
from scipy.io import wavfile

from .datasets import ProceduralDataset, all_headings
from .episodes import Episode, episodes_from_json, generate_episodes, read_json_gz
from .families import check_split, get_family, spectrogram_shape
from .navgraph import HEADING_STEPS, NavGraph
from .render import IMAGE_SIZE
from .scene import Scene
from .sounds import SoundBank

log = logging.getLogger(__name__)

SAMPLE_RATES = {"replica": 44100, "mp3d": 16000}
GRID_SIZES = {"replica": 0.5, "mp3d": 1.0}
# points.txt z minus this is habitat's y (SoundSpaces' own conversion).
HEIGHT_OFFSETS = {"replica": 1.5528907, "mp3d": 1.5}
UNHEARD_FOLDERS = {
    "train": "train_multiple",
    "val": "val_multiple_unheard",
    "test": "test_multiple_unheard",
}


def split_folder(split: str, sounds: str) -> str:
    check_split(split)
    if sounds == "heard":
        return f"{split}_telephone"
    if sounds == "unheard":
        return UNHEARD_FOLDERS[split]
    raise ValueError(
        f"sounds={sounds!r}: SoundSpaces data has 'heard' and 'unheard' (its own split) only"
    )


def rir_path(root: Path, ds: str, scene: str, heading: int, receiver: int, source: int) -> Path:
    azimuth = (-90 * heading) % 360
    return root / "binaural_rirs" / ds / scene / str(azimuth) / f"{receiver}_{source}.wav"


def read_points(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(indices (N,), xyz (N, 3)) of a points.txt; errors name the file."""
    if not path.is_file():
        raise FileNotFoundError(f"points file {path} does not exist")
    try:
        data = np.loadtxt(path, delimiter="\t", ndmin=2)
    except ValueError as exc:
        raise ValueError(f"points file {path} is malformed: {exc}") from None
    if data.shape[1] != 4 or len(data) == 0:
        raise ValueError(f"points file {path} must have rows of idx, x, y, z (tab-separated)")
    return data[:, 0].astype(np.int64), data[:, 1:]


def lattice_from_points(xy: np.ndarray, grid: float) -> np.ndarray:
    """Edges (E, 2) between points exactly one grid step apart along x or y."""
    cells = np.rint((xy - xy.min(axis=0)) / grid).astype(np.int64)
    index = {tuple(c): i for i, c in enumerate(cells)}
    edges = []
    for i, c in enumerate(cells):
        for step in HEADING_STEPS[[0, 3]]:  # +y and +x: each edge once
            j = index.get((c[0] + step[0], c[1] + step[1]))
            if j is not None:
                edges.append((i, j))
    return np.array(edges, dtype=np.int64).reshape(-1, 2)


class SoundSpacesDataset:
    """SoundSpaces 1.0 data on disk, served through the same interface as procedural families."""

    def __init__(self, root: str | Path, ds: str, sound_folder=None, allow_pickle: bool = False):
        self.root = Path(root)
        self.ds = ds
        self.name = f"soundspaces:{self.root}#{ds}"
        self.allow_pickle = allow_pickle
        meta = self.root / "metadata" / ds
        self._scene_names = sorted(p.name for p in meta.iterdir() if p.is_dir())
        if not self._scene_names:
            raise ValueError(f"dataset={self.name!r}: {meta} holds no scene folders")
        self.grid = GRID_SIZES.get(ds) or self._infer_grid()
        self.fs = SAMPLE_RATES.get(ds) or self._infer_fs()
        self.height_offset = HEIGHT_OFFSETS.get(ds, 1.5)
        folder = sound_folder or self.root / "sounds" / "1s_all"
        self.sounds = SoundBank(self.fs, folder)
        self._scenes: dict[str, Scene] = {}
        self._point_index: dict[str, np.ndarray] = {}
        self._episodes: dict[tuple[str, str], list[Episode]] = {}
        self._observations: dict[str, dict] = {}
        self._lock = threading.Lock()  # views are computed in threads: load each pickle once

    @classmethod
    def from_spec(cls, spec: str, sound_folder=None, allow_pickle=False) -> SoundSpacesDataset:
        """``soundspaces:<root>`` or ``soundspaces:<root>#<ds>`` (needed if several datasets)."""
        body = spec[len("soundspaces:") :]
        root, _, ds = body.partition("#")
        root_path = Path(root).expanduser()
        if not (root_path / "metadata").is_dir() and (root_path / "data" / "metadata").is_dir():
            root_path = root_path / "data"  # the SoundSpaces checkout (holding data/) was given
        meta = root_path / "metadata"
        if not root or not meta.is_dir():
            raise ValueError(
                f"dataset={spec!r}: {meta} does not exist (expected the SoundSpaces layout: "
                "<root>/metadata, <root>/binaural_rirs, <root>/datasets/audionav, ...; <root> "
                "is SoundSpaces' data/ folder or the folder that holds it)"
            )
        found = sorted(p.name for p in meta.iterdir() if p.is_dir())
        if not ds:
            if len(found) != 1:
                raise ValueError(f"dataset={spec!r}: {meta} holds {found}; name one as '#<ds>'")
            ds = found[0]
        elif ds not in found:
            raise ValueError(f"dataset={spec!r}: no {meta / ds} (found {found})")
        return cls(root_path, ds, sound_folder, allow_pickle)

    def _infer_grid(self) -> float:
        _, xyz = read_points(self.root / "metadata" / self.ds / self._scene_names[0] / "points.txt")
        d = np.linalg.norm(xyz[:, None, :2] - xyz[None, :, :2], axis=2)
        d[d < 1e-6] = np.inf
        return float(np.round(d.min(), 3))

    def _infer_fs(self) -> int:
        """Sampling rate of a dataset not named replica/mp3d: of its RIRs, else of its sounds."""
        for folder in (self.root / "binaural_rirs" / self.ds, self.root / "sounds" / "1s_all"):
            first = next(folder.rglob("*.wav"), None) if folder.is_dir() else None
            if first is not None:
                return wavfile.read(first, mmap=True)[0]
        raise ValueError(f"dataset={self.name!r}: no wav files to take the sampling rate from")

    @property
    def spectrogram_shape(self) -> tuple[int, int, int]:
        return spectrogram_shape(self.fs)

    # ---- scenes ----------------------------------------------------------------------------

    def scene(self, scene_id: str) -> Scene:
        if scene_id not in self._scenes:
            if scene_id not in self._scene_names:
                raise ValueError(f"scene {scene_id!r} is not in {self.root / 'metadata' / self.ds}")
            folder = self.root / "metadata" / self.ds / scene_id
            idx, xyz = read_points(folder / "points.txt")
            order = np.argsort(idx)
            idx, xy = idx[order], xyz[order, :2]
            graph_file = folder / "graph.pkl"
            if self.allow_pickle and graph_file.exists():
                edges = self._edges_from_pickle(graph_file, idx)
            else:
                if graph_file.exists():
                    log.warning(
                        "%s: rebuilding the lattice from points.txt; pass allow_pickle=True to use "
                        "graph.pkl (edges that cross thin walls are then removed)",
                        scene_id,
                    )
                edges = lattice_from_points(xy, self.grid)
            self._point_index[scene_id] = idx
            self._scenes[scene_id] = Scene(scene_id, NavGraph.from_edges(self.grid, xy, edges))
        return self._scenes[scene_id]

    def _edges_from_pickle(self, path: Path, idx: np.ndarray) -> np.ndarray:
        graph = _load_pickle(path)
        row = {int(v): i for i, v in enumerate(idx)}
        try:
            return np.array([(row[int(a)], row[int(b)]) for a, b in graph.edges()], dtype=np.int64)
        except (KeyError, AttributeError, TypeError, ValueError) as exc:
            raise ValueError(f"graph file {path} does not match points.txt: {exc}") from None

    def resolve_scene(self, scene_path: str) -> Scene:
        """The scene named anywhere in an episode's scene_id path."""
        for part in Path(str(scene_path)).parts:
            stem = part.rsplit(".", 1)[0]
            for name in (part, stem):
                if name in self._scene_names:
                    return self.scene(name)
        raise ValueError(f"scene_id {scene_path!r} names none of the scenes in metadata/{self.ds}")

    # ---- episodes --------------------------------------------------------------------------

    def episode_file(self, split: str, sounds: str) -> Path:
        folder = split_folder(split, sounds)
        return self.root / "datasets" / "audionav" / self.ds / "v1" / folder / f"{folder}.json.gz"

    def episodes(self, split: str, sounds: str) -> list[Episode]:
        key = (split, sounds)
        if key not in self._episodes:
            path = self.episode_file(split, sounds)
            data = read_json_gz(path)
            episodes = episodes_from_json(data, path, self.resolve_scene, self.height_offset)
            content = path.parent / "content"
            if not episodes and content.is_dir():
                for part in sorted(content.glob("*.json.gz")):
                    episodes += episodes_from_json(read_json_gz(part), part, self.resolve_scene)
            if not episodes:
                raise ValueError(f"episode file {path} holds no episodes")
            self._episodes[key] = episodes
        return self._episodes[key]

    def scene_ids(self, split: str) -> list[str]:
        for sounds in ("heard", "unheard"):
            if self.episode_file(split, sounds).exists():
                return sorted({e.scene_id for e in self.episodes(split, sounds)})
        raise FileNotFoundError(f"episode file {self.episode_file(split, 'heard')} does not exist")

    def sound_names(self, split: str, sounds: str) -> tuple[str, ...]:
        return tuple(sorted({e.sound for e in self.episodes(split, sounds)}))

    # ---- observations ----------------------------------------------------------------------

    def rirs_at(
        self, scene_id: str, source: int, receivers: np.ndarray, headings: np.ndarray
    ) -> np.ndarray:
        idx = self._point_index[scene_id]
        out = np.zeros((len(receivers), 2, self.fs), dtype=np.float32)
        for k, (r, h) in enumerate(zip(receivers, headings, strict=True)):
            path = rir_path(self.root, self.ds, scene_id, int(h), int(idx[r]), int(idx[source]))
            out[k] = self._read_rir(path)
        return out

    def rirs(self, scene_id: str, source: int, receivers: np.ndarray) -> np.ndarray:
        return all_headings(lambda n, h: self.rirs_at(scene_id, source, n, h), receivers)

    def _read_rir(self, path: Path) -> np.ndarray:
        if not path.is_file():
            raise FileNotFoundError(f"RIR file {path} does not exist")
        try:
            fs, data = wavfile.read(path)
        except (ValueError, OSError) as exc:
            raise ValueError(f"RIR file {path} cannot be read: {exc}") from None
        if fs != self.fs or data.ndim != 2 or data.shape[1] != 2:
            raise ValueError(
                f"RIR file {path}: expected 2 channels at {self.fs} Hz, got {data.shape} at {fs} Hz"
            )
        rir = np.zeros((2, self.fs), dtype=np.float32)
        n = min(len(data), self.fs)
        rir[:, :n] = data[:n].T
        return rir

    def require_views(self) -> None:
        if not self.allow_pickle:
            raise ValueError(
                "visual observations of SoundSpaces data come from the Python pickles in "
                f"{self.root / 'scene_observations' / self.ds}, which can run code when loaded: "
                "pass allow_pickle=True for files you trust, or visual='none'"
            )

    def views_at(
        self, scene_id: str, nodes: np.ndarray, headings: np.ndarray, depth: bool, rgb: bool
    ) -> dict:
        self.require_views()
        with self._lock:
            if scene_id not in self._observations:
                path = self.root / "scene_observations" / self.ds / f"{scene_id}.pkl"
                if not path.is_file():
                    raise FileNotFoundError(f"observation file {path} does not exist")
                self._observations[scene_id] = _load_pickle(path)
        obs = self._observations[scene_id]
        idx = self._point_index[scene_id]
        name = f"scene_observations/{self.ds}/{scene_id}.pkl"
        out = {}
        for key, on in (("depth", depth), ("rgb", rgb)):
            if not on:
                continue
            frames = []
            for n, h in zip(nodes, headings, strict=True):
                pose = (int(idx[n]), 90 * int(h) % 360)
                try:
                    raw = obs[pose][key]
                except (KeyError, TypeError, IndexError) as exc:
                    msg = f"{name} lacks {key!r} of (node, rotation) {pose}: {exc!r}"
                    raise ValueError(msg) from None
                frames.append(habitat_sensor(key, raw, f"{name} at {pose}"))
            out[key] = np.stack(frames)
        return out

    def views(self, scene_id: str, nodes: np.ndarray, depth: bool, rgb: bool) -> dict:
        return all_headings(lambda n, h: self.views_at(scene_id, n, h, depth, rgb), nodes)

    def stored_views(self, scene_id: str, depth: bool, rgb: bool) -> dict | None:
        return None


DEPTH_MAX_M = 10.0  # SoundSpaces' depth sensor: max_depth 10 m, normalized to [0, 1]


def habitat_sensor(key: str, raw, where: str) -> np.ndarray:
    """One raw habitat-sim frame as SoundSpaces' sensors hand it to the agent.

    The observation pickles hold habitat-sim's raw output: RGBA uint8 (H, W, 4) and depth in
    metres (H, W) or (H, W, 1). SoundSpaces keeps the first 3 colour channels and serves depth
    as clip(d, 0, 10) / 10. ``where`` names the file and pose in every error.
    """
    a = np.asarray(raw)
    if key == "rgb":
        if a.ndim != 3 or a.shape[2] not in (3, 4) or a.shape[:2] != (IMAGE_SIZE, IMAGE_SIZE):
            raise ValueError(
                f"{where}: rgb has shape {a.shape}, expected ({IMAGE_SIZE}, {IMAGE_SIZE}, 3 or 4)"
            )
        if a.dtype != np.uint8:
            if a.dtype.kind not in "iuf" or a.min() < 0 or a.max() > 255:
                raise ValueError(f"{where}: rgb values must be 0..255 (dtype {a.dtype})")
            a = a.astype(np.uint8)
        return a[:, :, :3]
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.shape != (IMAGE_SIZE, IMAGE_SIZE):
        raise ValueError(
            f"{where}: depth has shape {np.asarray(raw).shape}, expected "
            f"({IMAGE_SIZE}, {IMAGE_SIZE}) or ({IMAGE_SIZE}, {IMAGE_SIZE}, 1) in metres"
        )
    a = a.astype(np.float32)
    if not np.isfinite(a).all() or a.min() < 0:
        raise ValueError(f"{where}: depth must be finite metres >= 0")
    return (np.clip(a, 0.0, DEPTH_MAX_M) / DEPTH_MAX_M)[:, :, None]


def _load_pickle(path: Path):
    with open(path, "rb") as f:
        try:
            return pickle.load(f)
        except Exception as exc:  # a pickle can fail in many ways; report which file
            raise ValueError(f"pickle file {path} cannot be loaded: {exc}") from None


# --------------------------------------------------------------------------------------------
# Export


def export_soundspaces(
    family: str,
    out: str | Path,
    splits: tuple[str, ...] = ("val", "test"),
    sounds: tuple[str, ...] = ("heard",),
    max_episodes: int | None = None,
    views: bool = False,
    progress: Callable[[str, int], Callable[[int], None]] | None = None,
) -> dict:
    """Write a procedural family in the SoundSpaces 1.0 layout; returns counts of what it wrote.

    RIRs are written from every node to each goal of the exported episodes (4 azimuths each);
    SoundSpaces ships all pairs, which would be ~10^4 times larger. ``views`` also writes the
    observation pickles. ``progress(label, total)`` returns a per-item callback.
    """
    import gzip
    import json

    import networkx as nx

    from .cache import save_bytes
    from .episodes import episode_to_json

    fam = get_family(family)
    dataset = ProceduralDataset(fam)
    ds = fam.soundspaces_name
    out = Path(out)
    offset = HEIGHT_OFFSETS.get(ds, 1.5)
    counts = {"episodes": 0, "scenes": 0, "rirs": 0, "sounds": 0}
    selected: list[tuple[str, str, list[Episode]]] = []
    for split in splits:
        for snd in sounds:
            names = dataset.sound_names(split, snd)
            eps = dataset.episodes(split, snd)
            if eps is None:  # train: draw a fixed sample to ship
                scenes = [dataset.scene(s) for s in dataset.scene_ids(split)]
                eps = generate_episodes(
                    np.random.default_rng(0), scenes, names, max_episodes or 1000
                )
            selected.append((split, snd, eps[:max_episodes] if max_episodes else eps))
    goals: dict[str, set[int]] = {}
    for _, _, eps in selected:
        for e in eps:
            goals.setdefault(e.scene_id, set()).add(e.goal)

    def scene_path(scene_id: str) -> str:
        return f"{scene_id}/habitat/mesh_semantic.ply"

    for split, snd, eps in selected:
        folder = split_folder(split, snd)
        data = {
            "episodes": [
                episode_to_json(e, dataset.scene(e.scene_id), scene_path(e.scene_id), 0.0)
                for e in eps
            ]
        }
        path = out / "datasets" / "audionav" / ds / "v1" / folder / f"{folder}.json.gz"
        save_bytes(path, gzip.compress(json.dumps(data).encode(), mtime=0))
        counts["episodes"] += len(eps)

    for scene_id in sorted(goals):
        scene = dataset.scene(scene_id)
        graph = scene.graph
        meta = out / "metadata" / ds / scene_id
        meta.mkdir(parents=True, exist_ok=True)
        with open(meta / "points.txt", "w") as f:
            for i, (x, y) in enumerate(graph.positions):
                f.write(f"{i}\t{x:.6f}\t{y:.6f}\t{offset:.7f}\n")
        g = nx.Graph()
        for i, (x, y) in enumerate(graph.positions):
            g.add_node(i, point=[float(x), 0.0, float(-y)])
        g.add_edges_from(map(tuple, graph.edges().tolist()))
        save_bytes(meta / "graph.pkl", pickle.dumps(g))
        receivers = np.arange(graph.num_nodes)
        tick = progress(f"RIRs {scene_id}", len(goals[scene_id])) if progress else None
        for goal in sorted(goals[scene_id]):
            rirs = dataset.rirs(scene_id, goal, receivers)
            for r in receivers:
                for k in range(4):
                    path = rir_path(out, ds, scene_id, k, int(r), goal)
                    path.parent.mkdir(parents=True, exist_ok=True)
                    wavfile.write(path, dataset.fs, np.ascontiguousarray(rirs[r, k].T))
            counts["rirs"] += 4 * len(receivers)
            if tick:
                tick(1)
        if views:
            # habitat-sim's raw sensor output, as SoundSpaces' own pickles hold it: RGBA uint8
            # and depth in metres (the reader converts, as SoundSpaces' sensors do).
            table = dataset.views(scene_id, receivers, depth=True, rgb=True)
            alpha = np.full((*table["rgb"].shape[2:4], 1), 255, dtype=np.uint8)
            obs = {
                (int(n), 90 * k): {
                    "depth": table["depth"][n, k, :, :, 0] * DEPTH_MAX_M,
                    "rgb": np.concatenate([table["rgb"][n, k], alpha], axis=2),
                }
                for n in receivers
                for k in range(4)
            }
            target = out / "scene_observations" / ds / f"{scene_id}.pkl"
            save_bytes(target, pickle.dumps(obs))
        counts["scenes"] += 1

    sound_dir = out / "sounds" / "1s_all"
    sound_dir.mkdir(parents=True, exist_ok=True)
    names = sorted({e.sound for _, _, eps in selected for e in eps})
    for name in names:
        wavfile.write(sound_dir / f"{name}.wav", dataset.fs, dataset.sounds.get(name))
        counts["sounds"] += 1
    return counts
