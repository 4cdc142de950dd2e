"""A final evaluation's finished draws, kept in the run folder, so that an interrupted one (a
stopped worker, a machine that goes) goes on after its last whole draw instead of from the
start: a run's test and modality probes are 9,000 episodes, an hour or two on 2 cores, and a
final evaluation that always starts over may never fit between two interruptions.

A draw played again gives the same records (evaluation owns its randomness: evaluate.py), so a
kept draw stands for the one it replaces. It is used only for the same network weights and
the same evaluation (what ``key`` holds: for a run's final evaluation, train._final_key's
split, sounds, episodes, blanking, greedy or sampled, step limit; its seed is always 0);
anything else finds no kept draw and plays it.
"""

from __future__ import annotations

import gzip
import hashlib
import json
from dataclasses import fields
from pathlib import Path

import torch

from .files import explaining, write_atomic
from .tracking import EpisodeRecord

_FIELDS = {f.name for f in fields(EpisodeRecord)}


def weights_digest(model: torch.nn.Module) -> str:
    """SHA-256 of a network's parameters and buffers, in state-dict order."""
    h = hashlib.sha256()
    for name, tensor in model.state_dict().items():
        h.update(name.encode())
        h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


class KeptDraws:
    """Draws of one evaluation (``key``: what it is) under ``folder``, one file per draw."""

    def __init__(self, folder: Path, key: dict):
        self.folder = Path(folder)
        self.key = json.loads(json.dumps(key))  # as it reads back from the file
        digest = hashlib.sha256(json.dumps(self.key, sort_keys=True).encode()).hexdigest()
        self._name = f"{key.get('split')}-{key.get('blank') or 'none'}-{digest[:12]}"

    def _path(self, draw: int) -> Path:
        return self.folder / f"{self._name}-draw{draw}.json.gz"

    def get(self, draw: int) -> list[EpisodeRecord] | None:
        """The records of draw ``draw`` if it was kept for this evaluation, else None (also for a
        file that cannot be read: the draw is played again)."""
        path = self._path(draw)
        try:
            with gzip.open(path, "rt") as f:
                data = json.load(f)
        except (OSError, ValueError, EOFError):
            return None
        if data.get("key") != self.key or data.get("draw") != draw:
            return None
        records = data["records"]
        return [EpisodeRecord(**{k: v for k, v in r.items() if k in _FIELDS}) for r in records]

    def put(self, draw: int, records: list[EpisodeRecord]) -> None:
        """Keep a finished draw (written whole under a temporary name, then renamed)."""
        path, run_dir = self._path(draw), self.folder.parent  # <run folder>/final/
        with explaining(path, run_dir):
            self.folder.mkdir(exist_ok=True)  # not its parents: a removed run folder stays so
        data = {"key": self.key, "draw": draw, "records": [r.to_dict() for r in records]}
        write_atomic(path, gzip.compress(json.dumps(data, default=_plain).encode()), run_dir)


def _plain(value):
    """numpy scalars and arrays in a record, as JSON has them (exactly: float64 and int)."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} in an episode record")
