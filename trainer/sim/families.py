"""The procedural scene families and their fixed parameters (docs/SIMULATOR.md).

A family is plain data: how many scenes, how they split, the navigation grid, the sampling rate
of the impulse responses and the ranges the floor-plan generator draws from. Everything else
(scenes, graphs, episodes) is derived from a family and a scene index, deterministically.
"""

from __future__ import annotations

from dataclasses import dataclass

SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class Family:
    name: str
    counts: tuple[int, int, int]  # scenes in train / val / test
    grid: float  # navigation lattice spacing (m); also the forward step
    fs: int  # RIR and audio sampling rate (Hz)
    size: tuple[float, float]  # footprint side length range (m)
    rooms: tuple[int, int]  # number of rooms range
    min_room: int  # smallest room side, in grid cells
    corridor_prob: float  # chance that the first split leaves a corridor between two wings
    noisy: bool  # jittered walls and clutter (Matterport-like scans)
    ceiling: tuple[float, float]  # ceiling height range (m)
    furniture_density: float  # furniture pieces per m^2 of room floor
    clutter_density: float  # small clutter objects per m^2
    soundspaces_name: str  # the folder name used when exported in the SoundSpaces layout

    @property
    def num_scenes(self) -> int:
        return sum(self.counts)

    def scene_indices(self, split: str) -> range:
        """Scene indices of a split: train first, then val, then test."""
        check_split(split)
        i = SPLITS.index(split)
        start = sum(self.counts[:i])
        return range(start, start + self.counts[i])

    def scene_id(self, index: int) -> str:
        return f"{self.name}-{index:03d}"

    @property
    def spectrogram_shape(self) -> tuple[int, int, int]:
        return spectrogram_shape(self.fs)


def spectrogram_shape(fs: int) -> tuple[int, int, int]:
    """(frequency, time, ears) of the SoundSpaces spectrogram of a 1 s clip at ``fs``.

    257 STFT bins and 1 + fs // 160 centred frames, each 4x4 mean-pooled with zero padding:
    16 kHz gives 65x26, 44.1 kHz gives 65x69 (docs/SIMULATOR.md).
    """
    frames = 1 + fs // 160
    return (-(-257 // 4), -(-frames // 4), 2)


FAMILIES: dict[str, Family] = {
    f.name: f
    for f in (
        Family(
            name="replica-like",
            counts=(9, 4, 5),
            grid=0.5,
            fs=44100,
            size=(4.5, 9.5),  # see docs/SIMULATOR.md: sized so the Random row matches
            rooms=(1, 6),
            min_room=5,
            corridor_prob=0.0,
            noisy=False,
            ceiling=(2.5, 3.0),
            furniture_density=0.12,
            clutter_density=0.0,
            soundspaces_name="replica",
        ),
        Family(
            name="mp3d-like",
            counts=(59, 10, 16),
            grid=1.0,
            fs=16000,
            size=(13.0, 30.0),
            rooms=(5, 20),
            min_room=4,
            corridor_prob=0.7,
            noisy=True,
            ceiling=(2.4, 3.2),
            furniture_density=0.06,
            clutter_density=0.05,
            soundspaces_name="mp3d",
        ),
        Family(
            # 1-2 rooms at 16 kHz: smoke tests and learning curves that fit a 2-core CPU.
            name="tiny",
            counts=(4, 2, 2),
            grid=0.5,
            fs=16000,
            size=(3.5, 6.0),
            rooms=(1, 2),
            min_room=5,
            corridor_prob=0.0,
            noisy=False,
            ceiling=(2.5, 2.8),
            furniture_density=0.08,
            clutter_density=0.0,
            soundspaces_name="tiny",
        ),
    )
}


def get_family(name: str) -> Family:
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(
            f"dataset={name!r} is not a known family; choose one of {sorted(FAMILIES)} "
            "or 'soundspaces:<root>'"
        ) from None


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"split={split!r} is not one of {SPLITS}")
    return split
