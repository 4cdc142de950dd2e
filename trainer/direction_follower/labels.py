"""The Direction Follower's supervision: the direction of arrival (DoA) of a goal's sound at a
receiver, from the simulator's geometry, and samples of (spectrogram, DoA, at goal) to train on.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..sim import (
    AcousticModel,
    ProceduralDataset,
    audio_fft_size,
    binaural_audio,
    binaural_spectrogram,
    head_frame,
    resolve_dataset,
)

# Receivers per sampled goal: the goal itself (the stop positives, 1 in 8), two within two hops
# (the stop head's hard negatives) and five anywhere in the scene.
NEAR_GOAL_RECEIVERS, NEAR_GOAL_HOPS = 2, 2
OTHER_RECEIVERS = 5


def direction_of_arrival(
    model: AcousticModel, source: np.ndarray, receiver: np.ndarray
) -> np.ndarray:
    """Plan-frame unit vector (2,) from the receiver towards where the main sound comes from.

    The main path is the direct sound when the source is in sight, else the sound diffracted
    around door jambs (arriving from the last corner); the straight line to the source when
    neither exists. A source on the receiver gives the zero vector (no direction).
    """
    paths, _ = model.paths(source, receiver)
    for kind in ("direct", "diffracted"):
        if kind in paths.kind:
            d = paths.direction[paths.kind.index(kind), :2]
            break
    else:
        d = np.asarray(source, dtype=np.float64)[:2] - np.asarray(receiver, dtype=np.float64)[:2]
    norm = np.linalg.norm(d)
    return d / norm if norm > 1e-9 else np.zeros(2)


def relative_angle(direction: np.ndarray, heading: int) -> float:
    """Angle (rad, in (-pi, pi], positive to the left) of a plan direction seen from a heading."""
    forward, left = head_frame(math.radians(90.0 * heading))
    return math.atan2(float(direction @ left[:2]), float(direction @ forward[:2]))


def _procedural(dataset) -> ProceduralDataset:
    if not isinstance(dataset, ProceduralDataset):
        raise ValueError(
            f"dataset {dataset.name!r}: DoA labels need the simulator's floor plans, which only "
            "the procedural datasets (replica-like, mp3d-like, tiny) have"
        )
    return dataset


def doa_labels(
    dataset: ProceduralDataset, scene_id: str, goal: int, receivers: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """DoA angles (R, 4 headings) relative to each heading, and at_goal (R,) = receiver is goal."""
    model = _procedural(dataset).acoustics(scene_id)
    pos = dataset.scene(scene_id).graph.positions
    angles = np.zeros((len(receivers), 4))
    for i, r in enumerate(receivers):
        d = direction_of_arrival(model, pos[goal], pos[r])
        angles[i] = [relative_angle(d, k) for k in range(4)]
    return angles, np.asarray(receivers) == goal


@dataclass
class DoASamples:
    """Spectrograms (N, F, T, 2) with their DoA angle (N,) rad and at_goal (N,) labels.

    Rows 4r .. 4r + 3 are headings 0 .. 3 of one receiver node.
    """

    spectrogram: np.ndarray
    angle: np.ndarray
    at_goal: np.ndarray

    def __len__(self) -> int:
        return len(self.angle)


def sample_doa_data(
    dataset: str,
    split: str = "train",
    sounds: str = "heard",
    num_nodes: int = 1000,
    seed: int = 0,
    progress: Callable[[int], object] | None = None,
) -> DoASamples:
    """Labelled spectrograms of ``num_nodes`` receiver nodes (4 headings each) of ``split``.

    Goals are drawn uniformly over the split's nodes, a sound per goal from the split's sounds;
    the spectrograms are made exactly as the env makes them.
    """
    ds = _procedural(resolve_dataset(dataset))
    rng = np.random.default_rng(seed)
    scene_ids = ds.scene_ids(split)
    sizes = np.array([ds.scene(s).graph.num_nodes for s in scene_ids], dtype=np.float64)
    names = ds.sound_names(split, sounds)
    fft_size = audio_fft_size(ds.fs)
    specs, angles, at_goal = [], [], []
    done = 0
    while done < num_nodes:
        scene_id = scene_ids[rng.choice(len(scene_ids), p=sizes / sizes.sum())]
        graph = ds.scene(scene_id).graph
        goal = int(rng.integers(graph.num_nodes))
        hops = graph.hops[goal]
        near = np.flatnonzero((hops >= 1) & (hops <= NEAR_GOAL_HOPS))
        receivers = np.concatenate(
            [
                [goal],
                rng.choice(near, NEAR_GOAL_RECEIVERS),
                rng.integers(graph.num_nodes, size=OTHER_RECEIVERS),
            ]
        )[: num_nodes - done]
        clip = ds.sounds.spectrum(names[int(rng.integers(len(names)))], fft_size)
        rirs = ds.rirs(scene_id, goal, receivers)
        spec = binaural_spectrogram(binaural_audio(clip, rirs, ds.fs))  # (R, 4, F, T, 2)
        a, g = doa_labels(ds, scene_id, goal, receivers)
        specs.append(spec.reshape(-1, *spec.shape[2:]))
        angles.append(a.reshape(-1))
        at_goal.append(np.repeat(g, 4))
        done += len(receivers)
        if progress is not None:
            progress(len(receivers))
    return DoASamples(
        np.concatenate(specs), np.concatenate(angles).astype(np.float32), np.concatenate(at_goal)
    )
