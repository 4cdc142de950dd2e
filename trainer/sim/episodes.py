"""AudioGoal episodes: sampling, the fixed val/test sets, and the SoundSpaces json.gz format.

An episode is a scene, a start node and heading, a goal node (where the sound plays) and a
sound. Train episodes are drawn on the fly from the env's seed; val (500) and test (1000)
episodes are fixed per dataset and sound split and stored as SoundSpaces files, so results are
comparable across runs and can be read by SoundSpaces' own code.
"""

from __future__ import annotations

import gzip
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .cache import save_bytes
from .coords import habitat_to_plan, heading_to_quaternion, plan_to_habitat, quaternion_to_heading
from .scene import Scene

NUM_EPISODES = {"val": 500, "test": 1000}
MIN_GEODESIC = 4.0  # m, SoundSpaces' filter; scaled down in scenes too small for it
RATIO_THRESHOLD = 1.1  # geodesic / euclidean
RATIO_KEEP_BELOW = 0.1  # share of near-straight episodes kept anyway


@dataclass(frozen=True)
class Episode:
    episode_id: str
    scene_id: str
    start: int  # node index
    heading: int  # 0..3, rotation 90 * heading degrees
    goal: int  # node index of the sound source
    sound: str  # sound name without extension
    geodesic_distance: float  # m
    num_action: int  # n*: fewest actions including STOP


def min_geodesic(scene: Scene) -> float:
    """4 m as in SoundSpaces, or 40 % of the scene's largest geodesic distance if smaller."""
    return min(MIN_GEODESIC, 0.4 * float(scene.graph.hops.max()) * scene.graph.grid)


def sample_episode(
    rng: np.random.Generator, scene: Scene, sounds: Sequence[str], episode_id: str = ""
) -> Episode:
    """One random episode in ``scene`` that passes the SoundSpaces filters.

    Geodesic distance above ``min_geodesic``; geodesic / euclidean above 1.1 except for 10 % of
    the episodes; and a hop-shortest path that needs only n* actions, so that the oracle agent
    scores SPL = SNA = 1 (navgraph.NavGraph.is_action_consistent).
    """
    graph = scene.graph
    floor = min_geodesic(scene)
    for _ in range(10_000):
        goal, start = (int(v) for v in rng.integers(graph.num_nodes, size=2))
        geodesic = graph.geodesic(start, goal)
        if geodesic < floor:
            continue
        euclid = float(np.linalg.norm(graph.positions[start] - graph.positions[goal]))
        if geodesic / euclid <= RATIO_THRESHOLD and rng.random() >= RATIO_KEEP_BELOW:
            continue
        heading = int(rng.integers(4))
        if not graph.is_action_consistent(start, heading, goal):
            continue
        return Episode(
            episode_id=episode_id,
            scene_id=scene.scene_id,
            start=start,
            heading=heading,
            goal=goal,
            sound=str(sounds[int(rng.integers(len(sounds)))]),
            geodesic_distance=geodesic,
            num_action=graph.num_action(start, heading, goal),
        )
    raise RuntimeError(f"no valid episode found in scene {scene.scene_id}")


def generate_episodes(
    rng: np.random.Generator, scenes: Sequence[Scene], sounds: Sequence[str], count: int
) -> list[Episode]:
    """``count`` episodes over ``scenes`` (a scene drawn uniformly for each), ids "0".."count-1"."""
    return [
        sample_episode(rng, scenes[int(rng.integers(len(scenes)))], sounds, str(k))
        for k in range(count)
    ]


# --------------------------------------------------------------------------------------------
# SoundSpaces json.gz


def episode_to_json(ep: Episode, scene: Scene, scene_path: str, height: float = 0.0) -> dict:
    pos = scene.graph.positions
    return {
        "episode_id": ep.episode_id,
        "scene_id": scene_path,
        "start_position": plan_to_habitat(pos[ep.start], height),
        "start_rotation": heading_to_quaternion(ep.heading),
        "info": {
            "geodesic_distance": ep.geodesic_distance,
            "num_action": ep.num_action,
            "sound": f"{ep.sound}.wav",
        },
        "goals": [{"position": plan_to_habitat(pos[ep.goal], height), "radius": 1e-05}],
        "start_room": None,
        "shortest_paths": None,
    }


def save_episodes(
    path: Path, episodes: Sequence[Episode], scenes: dict[str, Scene], scene_path=lambda s: s
) -> None:
    data = {
        "episodes": [
            episode_to_json(e, scenes[e.scene_id], scene_path(e.scene_id)) for e in episodes
        ]
    }
    save_bytes(Path(path), gzip.compress(json.dumps(data).encode(), mtime=0))


def read_json_gz(path: Path) -> dict:
    """A json.gz file, with errors that name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"episode file {path} does not exist")
    try:
        with gzip.open(path, "rt") as f:
            data = json.load(f)
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"episode file {path} is not valid gzipped JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("episodes"), list):
        raise ValueError(f"episode file {path} has no 'episodes' list")
    return data


def episodes_from_json(
    data: dict, path: Path, resolve_scene: Callable[[str], Scene], height: float = 0.0
) -> list[Episode]:
    """Episodes of a SoundSpaces file; ``resolve_scene`` maps its scene_id to a Scene."""
    out = []
    for k, e in enumerate(data["episodes"]):
        try:
            scene = resolve_scene(e["scene_id"])
            graph = scene.graph
            tol = graph.grid / 2
            start = graph.nearest_node(habitat_to_plan(e["start_position"]), tol)
            goal = graph.nearest_node(habitat_to_plan(e["goals"][0]["position"]), tol)
            heading = quaternion_to_heading(e["start_rotation"])
            info = e.get("info") or {}
            sound = str(info.get("sound", "telephone.wav"))
            geodesic = float(info.get("geodesic_distance", graph.geodesic(start, goal)))
            n_star = int(info.get("num_action", graph.num_action(start, heading, goal)))
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            raise ValueError(f"episode file {path}: episode #{k} is malformed: {exc}") from None
        out.append(
            Episode(
                episode_id=str(e.get("episode_id", k)),
                scene_id=scene.scene_id,
                start=start,
                heading=heading,
                goal=goal,
                sound=sound[:-4] if sound.endswith(".wav") else sound,
                geodesic_distance=geodesic,
                num_action=n_star,
            )
        )
    return out
