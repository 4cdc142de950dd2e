"""The dataset an env's ``dataset`` argument names: a procedural family or SoundSpaces data.

Kept apart from datasets.py (the procedural kind) and soundspaces.py (the real one), which
builds on it, so that neither imports the other back.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from .datasets import Dataset, ProceduralDataset
from .families import get_family
from .soundspaces import SoundSpacesDataset


@lru_cache(maxsize=16)
def resolve_dataset(
    dataset: str, sound_folder: str | Path | None = None, allow_pickle: bool = False
) -> Dataset:
    """The dataset named by an env's ``dataset`` argument.

    One object per process and arguments, so every env shares its scenes, acoustic models and
    renderers (and the simulator's worker processes rebuild the same one from the same
    arguments, sim_pool.py).
    """
    if not isinstance(dataset, str):
        raise ValueError(f"dataset={dataset!r} must be a string")
    if dataset.startswith("soundspaces:"):
        return SoundSpacesDataset.from_spec(dataset, sound_folder, allow_pickle)
    return ProceduralDataset(get_family(dataset), sound_folder)
