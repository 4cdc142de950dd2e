"""Checkpoints: model, optimiser, the state between updates and step counters, saved atomically.

Loaded with ``torch.load(weights_only=True)``: a checkpoint holds tensors and plain data only,
so opening one cannot run code. Only a checkpoint of the same network loads. Each is written
with the sha256 of its bytes beside it (``ckpt_000050.pt.sha256``), and loading checks it and
that the weights are finite: torch reads a file with damaged tensor bytes without a word, and
the run would train on from NaN weights. A checkpoint without a checksum (written before
checksums, or copied without it) loads when its weights are finite.
"""

from __future__ import annotations

import hashlib
import io
import re
from collections.abc import Callable
from pathlib import Path

import torch

from .config import ConfigError, RunConfig, make_config
from .files import explaining, write_atomic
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


def checksum_path(path: str | Path) -> Path:
    """The file beside a checkpoint holding the sha256 of its bytes."""
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def save_checkpoint(path: Path, **content) -> None:
    """Write the checkpoint whole (a temporary file, then a rename), then its checksum. The
    checksum of an earlier file of that name goes first: a kill in between leaves a checkpoint
    without a checksum (loaded as one from before checksums), never one with a wrong one."""
    run_dir = path.parent.parent  # <run folder>/checkpoints/ (checkpoint_path)
    buffer = io.BytesIO()  # the bytes in memory: their checksum, and a full disk said as such
    torch.save({"format": FORMAT, **content}, buffer)
    data = buffer.getbuffer()
    with explaining(path, run_dir):
        path.parent.mkdir(exist_ok=True)  # not its parents: a removed run folder stays removed
        checksum_path(path).unlink(missing_ok=True)
    write_atomic(path, data, run_dir)
    write_atomic(checksum_path(path), hashlib.sha256(data).hexdigest() + "\n", run_dir)


def _read_checked(path: Path) -> bytes:
    """A checkpoint's bytes, if they are those its checksum was written for (or it has none)."""
    data = path.read_bytes()
    sidecar = checksum_path(path)
    if not sidecar.is_file():
        return data
    if sidecar.read_bytes().strip() != hashlib.sha256(data).hexdigest().encode():
        raise ValueError(
            f"checkpoint {path} is damaged: its bytes do not match the sha256 written with it "
            f"({sidecar.name})"
        )
    return data


def non_finite(ckpt: dict) -> str | None:
    """The name of the first weight or optimiser state holding NaN or inf; None if none."""
    tensors = dict(ckpt["model"])
    for index, state in ckpt.get("optimizer", {}).get("state", {}).items():
        tensors.update({f"optimizer state {index} {k}": v for k, v in state.items()})
    for name, value in tensors.items():
        # A float64 sum is NaN or inf exactly when an element is (float32 values cannot
        # overflow it), and costs half of a mask the tensor's size.
        if torch.is_tensor(value) and value.is_floating_point():
            if not value.sum(dtype=torch.float64).isfinite():
                return name
    return None


def load_checkpoint(path: str | Path) -> dict:
    """A checkpoint whose checksum holds and whose weights are finite; ValueError naming the
    file otherwise."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    data = _read_checked(path)
    try:
        ckpt = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a damaged or foreign file
        raise ValueError(f"checkpoint {path} cannot be read: {exc}") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT or "model" not in ckpt:
        raise ValueError(f"checkpoint {path} is not an AVNav Lab checkpoint")
    if (name := non_finite(ckpt)) is not None:
        raise ValueError(f"checkpoint {path} holds non-finite weights (NaN or inf in {name})")
    return ckpt


def newest_good_checkpoint(
    out_dir: str | Path, up_to: int | None, say: Callable[[str], None]
) -> tuple[Path, dict] | None:
    """The newest of a run folder's numbered checkpoints that loads (at or before update
    ``up_to``, if given), loaded; each newer one that does not is said (``say``) and skipped.
    None if none loads."""
    for update, path in reversed(list_checkpoints(out_dir)):
        if up_to is not None and update > up_to:
            continue
        try:
            return path, load_checkpoint(path)
        except ValueError as exc:
            say(f"{exc}: skipped")
    return None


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
