"""Checkpoints: model, optimiser, the state between updates and step counters, saved atomically.

Loaded with ``torch.load(weights_only=True)``: a checkpoint holds tensors and plain data only,
so opening one cannot run code. Only a checkpoint of the same network loads.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import torch

from .config import ConfigError, RunConfig, make_config
from .fusions import fusion_spec
from .models.policy import AudioNavPolicy
from .sim import STOP

FORMAT = 1
_NAME = re.compile(r"ckpt_(\d+)\.pt$")


def observation_shapes(config: RunConfig) -> dict[str, tuple[int, ...]]:
    """Observation shapes of the env a config describes, without building the env."""
    from .sim import resolve_dataset

    shapes: dict[str, tuple[int, ...]] = {}
    if config.visual in ("depth", "both"):
        shapes["depth"] = (128, 128, 1)
    if config.visual in ("rgb", "both"):
        shapes["rgb"] = (128, 128, 3)
    if config.audio:
        shapes["spectrogram"] = resolve_dataset(config.dataset).spectrogram_shape
    return shapes


def build_policy(config: RunConfig) -> AudioNavPolicy:
    params = {p: getattr(config, p) for p in fusion_spec(config.fusion).params}
    policy = AudioNavPolicy(observation_shapes(config), config.fusion, **params)
    if config.init == "he":
        for encoder in (policy.visual_encoder, policy.audio_encoder):
            for layer in encoder.modules() if encoder is not None else ():
                if isinstance(layer, torch.nn.Conv2d | torch.nn.Linear):
                    torch.nn.init.kaiming_normal_(layer.weight, nonlinearity="relu")
    with torch.no_grad():
        policy.actor.bias[STOP] = config.stop_logit_init
    # NHWC convolutions: the observations arrive channels-last.
    return policy.to(memory_format=torch.channels_last)


def checkpoint_path(out_dir: str | Path, update: int) -> Path:
    return Path(out_dir) / "checkpoints" / f"ckpt_{update:06d}.pt"


def list_checkpoints(out_dir: str | Path) -> list[tuple[int, Path]]:
    """(update, path) of a run's numbered checkpoints, oldest first."""
    folder = Path(out_dir) / "checkpoints"
    found = [(int(m.group(1)), p) for p in folder.glob("ckpt_*.pt") if (m := _NAME.search(p.name))]
    return sorted(found)


def save_checkpoint(path: Path, **content) -> None:
    """Write through a temporary file and rename, so a kill never leaves half a checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save({"format": FORMAT, **content}, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a damaged or foreign file
        raise ValueError(f"checkpoint {path} cannot be read: {exc}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT or "model" not in ckpt:
        raise ValueError(f"checkpoint {path} is not an AVNav Lab checkpoint")
    return ckpt


def load_policy(
    path: str | Path, config: RunConfig | None = None
) -> tuple[RunConfig, AudioNavPolicy, dict]:
    """The policy of a checkpoint; with ``config``, refuse a checkpoint of another network."""
    ckpt = load_checkpoint(path)
    saved = make_config(ckpt["config"])
    if config is not None and saved.model_signature() != config.model_signature():
        diff = {
            k: (v, config.model_signature()[k])
            for k, v in saved.model_signature().items()
            if config.model_signature()[k] != v
        }
        raise ConfigError(
            f"checkpoint {path} holds a different network: "
            + ", ".join(
                f"{k}: {a!r} in the checkpoint, {b!r} in the config" for k, (a, b) in diff.items()
            )
        )
    policy = build_policy(config or saved)
    try:
        policy.load_state_dict(ckpt["model"])
    except RuntimeError as exc:
        raise ConfigError(f"checkpoint {path} does not fit the network: {exc}") from None
    return config or saved, policy, ckpt
