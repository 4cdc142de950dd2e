"""``RunConfig``: the one description of a run, from the CLI, the API and presets alike.

Defaults are SoundSpaces' AV-Nav PPO settings for Replica (docs/TRAINING.md); presets.py holds the
paper's experiments as plain overrides of these fields. Unknown fields are an error, and every
field is checked before a run starts, so a typo fails in seconds with the field's name.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from .fusions import FUSIONS
from .sim import SIM_VERSION

Fusion = Literal[tuple(FUSIONS)]  # the fusion table's names (the schema's enum)

# The launch form's sections, in order: every field says which one it belongs to (its JSON
# schema's "section"), so the form groups 40 fields into cards a reader can scan.
SECTIONS = ("environment", "model", "PPO", "evaluation", "checkpoints and logs", "resources")
_ENVIRONMENT, _MODEL, _PPO, _EVALUATION, _LOGS, _RESOURCES = ({"section": s} for s in SECTIONS)


class RunConfig(BaseModel):
    # No inf / NaN anywhere: a run with entropy_coef=inf would fail on NaN logits after it was
    # queued, and JSON cannot store either.
    model_config = ConfigDict(
        extra="forbid",
        validate_assignment=True,
        allow_inf_nan=False,
        json_schema_extra={"sections": list(SECTIONS)},
    )

    # The task (trainer/sim)
    dataset: str = Field(
        "replica-like", description="replica-like, mp3d-like, tiny", json_schema_extra=_ENVIRONMENT
    )
    sounds: Literal["heard", "unheard"] = Field(
        "heard",
        description="telephone, or 73/11/18 sounds",
        json_schema_extra=_ENVIRONMENT,
    )
    visual: Literal["depth", "rgb", "both", "none"] = Field("depth", json_schema_extra=_ENVIRONMENT)
    audio: bool = Field(True, json_schema_extra=_ENVIRONMENT)
    max_episode_steps: int = Field(
        500,
        ge=1,
        le=10_000,
        description="training episodes are cut after this many actions",
        json_schema_extra=_ENVIRONMENT,
    )
    eval_max_episode_steps: int = Field(
        500,
        ge=1,
        le=10_000,
        description="evaluation episodes: the task's limit (SoundSpaces: 500)",
        json_schema_extra=_ENVIRONMENT,
    )

    # The network
    fusion: Fusion = Field(
        "concat", description="concat = SoundSpaces AV-Nav baseline", json_schema_extra=_MODEL
    )
    beta_init: float = Field(
        0.2, gt=0.0, le=1.0, description="CRFN: initial beta_v, beta_a", json_schema_extra=_MODEL
    )
    interaction_layers: int = Field(
        1,
        ge=1,
        le=4,
        description="CRFN: Linear+ReLU layers in U_v, U_a",
        json_schema_extra=_MODEL,
    )

    init: Literal["soundspaces", "he"] = Field(
        "soundspaces",
        description="encoder init: habitat's kaiming_normal_(a=gain('relu')), which starts "
        "features ~0.6x smaller per layer, or proper He init (quick presets)",
        json_schema_extra=_MODEL,
    )
    stop_logit_init: float = Field(
        0.0,
        ge=-10.0,
        le=10.0,
        description="initial bias of the STOP logit; negative keeps early episodes from "
        "ending after a few random steps",
        json_schema_extra=_MODEL,
    )

    # PPO (SoundSpaces: audiogoal_depth.yaml)
    num_envs: int = Field(
        5, ge=1, le=1024, description="parallel environments", json_schema_extra=_PPO
    )
    rollout_steps: int = Field(150, ge=1, le=10_000, json_schema_extra=_PPO)
    num_updates: int = Field(40_000, ge=1, le=10_000_000, json_schema_extra=_PPO)
    ppo_epochs: int = Field(4, ge=1, le=64, json_schema_extra=_PPO)
    num_mini_batch: int = Field(
        1, ge=1, le=256, description="must divide num_envs", json_schema_extra=_PPO
    )
    clip: float = Field(0.1, gt=0.0, le=1.0, json_schema_extra=_PPO)
    value_loss_coef: float = Field(0.5, ge=0.0, le=100.0, json_schema_extra=_PPO)
    clip_value_loss: bool = Field(
        True,
        description="clip the value update to +-clip around the rollout's values",
        json_schema_extra=_PPO,
    )
    entropy_coef: float = Field(0.20, ge=0.0, le=10.0, json_schema_extra=_PPO)
    lr: float = Field(2.5e-4, gt=0.0, le=1.0, json_schema_extra=_PPO)
    adam_eps: float = Field(1e-5, gt=0.0, le=1.0, json_schema_extra=_PPO)
    max_grad_norm: float = Field(0.5, gt=0.0, le=1000.0, json_schema_extra=_PPO)
    gamma: float = Field(0.99, gt=0.0, le=1.0, json_schema_extra=_PPO)
    gae_lambda: float = Field(0.95, ge=0.0, le=1.0, json_schema_extra=_PPO)
    linear_lr_decay: bool = Field(True, json_schema_extra=_PPO)
    linear_clip_decay: bool = Field(True, json_schema_extra=_PPO)

    # Schedule
    checkpoint_interval: int = Field(
        50,
        ge=1,
        le=10_000_000,
        description="updates between checkpoints",
        json_schema_extra=_LOGS,
    )
    keep_checkpoints: int = Field(
        2,
        ge=1,
        le=1000,
        description="most recent checkpoints kept (+ best)",
        json_schema_extra=_LOGS,
    )
    eval_interval: int = Field(
        0,
        ge=0,
        le=10_000_000,
        description="updates between val evaluations; 0 = at the end",
        json_schema_extra=_EVALUATION,
    )
    eval_episodes: int = Field(
        500, ge=1, le=1000, description="val episodes per evaluation", json_schema_extra=_EVALUATION
    )
    eval_deterministic: bool = Field(
        False, description="greedy actions (SoundSpaces samples)", json_schema_extra=_EVALUATION
    )
    test_episodes: int = Field(
        1000,
        ge=0,
        le=1000,
        description="the run's result: its best val checkpoint on this many test episodes at "
        "the end (SoundSpaces: all 1,000); 0 = no test evaluation",
        json_schema_extra=_EVALUATION,
    )
    test_draws: int = Field(
        1,
        ge=1,
        le=20,
        description="test evaluation draws (draw k samples with seed k), averaged",
        json_schema_extra=_EVALUATION,
    )
    probe: Literal["none", "shuffle", "mean", "zero"] = Field(
        "none",
        description="modality probe at the end: the test episodes again with audio and with "
        "vision replaced by another episode's observation (shuffle), the split's mean, or zeros",
        json_schema_extra=_EVALUATION,
    )
    train_episode_log_interval: int = Field(
        10,
        ge=1,
        le=10_000_000,
        description="updates between train maps",
        json_schema_extra=_LOGS,
    )
    stats_window: int = Field(
        50,
        ge=1,
        le=100_000,
        description="episodes in the train/* running means",
        json_schema_extra=_LOGS,
    )

    # Which simulator the run is for: results and checkpoints of another version (another
    # unheard split, other RIRs) are not comparable, so runs group by it and never resume
    # across it. Set from the code; a stored config without it: sim_version_of.
    sim_version: int = Field(
        SIM_VERSION,
        ge=1,
        description="simulator version (trainer/sim/cache.py), set for you",
        json_schema_extra=_ENVIRONMENT,
    )

    # System
    seed: int = Field(
        0,
        ge=0,
        le=2**31 - 1,
        description="stored as a 32-bit integer",
        json_schema_extra=_RESOURCES,
    )
    device: Literal["auto", "cpu", "cuda"] = Field("auto", json_schema_extra=_RESOURCES)
    # fp32 by default until bf16 is shown to learn the same (docs/BENCHMARKS.md, "Time to
    # result": both 1-epoch candidates that dropped between val checks ran in bf16).
    precision: Literal["auto", "fp32", "bf16"] = Field(
        "fp32",
        description="the networks' arithmetic: bf16 autocast or fp32; auto = bf16 where the "
        "hardware has it (AMX / AVX-512 BF16, CUDA), fp32 elsewhere; a run records the one used",
        json_schema_extra=_RESOURCES,
    )
    torch_threads: int = Field(
        0, ge=0, le=1024, description="0 = one per core", json_schema_extra=_RESOURCES
    )
    cpus: float = Field(
        1.0,
        gt=0.0,
        le=1024.0,
        description="CPUs a cluster scheduler reserves",
        json_schema_extra=_RESOURCES,
    )
    gpus: float = Field(
        0.0,
        ge=0.0,
        le=64.0,
        description="GPUs a cluster scheduler reserves",
        json_schema_extra=_RESOURCES,
    )

    @field_validator("dataset")
    @classmethod
    def _known_dataset(cls, v: str) -> str:
        from .sim import FAMILIES

        if v in FAMILIES or v.startswith("soundspaces:"):
            return v
        raise ValueError(f"must be one of {sorted(FAMILIES)} or 'soundspaces:<root>'")

    @model_validator(mode="before")
    @classmethod
    def _legacy_bf16(cls, data: Any) -> Any:
        # Configs stored before ``precision`` said ``bf16: true/false``.
        if isinstance(data, dict) and "bf16" in data:
            data = dict(data)
            bf16 = data.pop("bf16")
            data.setdefault("precision", "bf16" if bf16 else "fp32")
        return data

    @model_validator(mode="after")
    def _consistent(self) -> RunConfig:
        if self.visual == "none" and not self.audio:
            raise ValueError("visual='none' and audio=false leave the agent no input")
        if self.fusion != "concat" and (self.visual == "none" or not self.audio):
            raise ValueError(f"fusion={self.fusion!r} needs both modalities; use 'concat'")
        if self.probe != "none" and not self.test_episodes:
            raise ValueError("probe runs on the test episodes: set test_episodes > 0")
        if self.probe == "shuffle" and self.test_episodes < 2:
            raise ValueError(
                "probe='shuffle' takes another episode's observation: test_episodes >= 2"
            )
        if self.probe != "none" and (self.visual == "none" or not self.audio):
            raise ValueError("probe blanks one of two modalities: it needs both audio and vision")
        if self.num_envs % self.num_mini_batch:
            raise ValueError(
                f"num_mini_batch={self.num_mini_batch} must divide num_envs={self.num_envs}"
            )
        return self

    @property
    def total_frames(self) -> int:
        return self.num_updates * self.rollout_steps * self.num_envs

    def model_signature(self) -> dict[str, Any]:
        """The fields that fix the network's shape: a checkpoint only loads into the same."""
        keys = ("dataset", "visual", "audio", "fusion", "interaction_layers")
        return {k: getattr(self, k) for k in keys}


class ConfigError(ValueError):
    """A bad config, with one line per problem naming the field.

    ``problems`` holds the same as (field, message) pairs, for forms that show each error next
    to its field.
    """

    def __init__(self, message: str, problems: list[tuple[str, str]] | None = None):
        super().__init__(message)
        self.problems = problems or []


def problems(error: ValidationError) -> list[tuple[str, str]]:
    out = []
    for e in error.errors():
        field = ".".join(str(p) for p in e["loc"]) or "config"
        msg = e["msg"].removeprefix("Value error, ")
        if e["type"] == "extra_forbidden":
            msg = "unknown field (see `avnav presets --fields`)"
        out.append((field, msg))
    return out


def describe(error: ValidationError) -> str:
    return "; ".join(f"{field}: {msg}" for field, msg in problems(error))


def make_config(base: dict | None = None, **overrides: Any) -> RunConfig:
    try:
        return RunConfig(**{**(base or {}), **overrides})
    except ValidationError as exc:
        raise ConfigError(describe(exc), problems(exc)) from None


def parse_set(items: list[str]) -> dict[str, Any]:
    """``--set key=value`` pairs; values are read as JSON when they parse, else as strings."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"--set {item!r}: expected key=value")
        if key not in RunConfig.model_fields:
            raise ConfigError(f"--set {key}: unknown field (see `avnav presets --fields`)")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            out[key] = raw
    return out


# What a resume may change (`avnav resume ID --set lr=...`): the optimisation's knobs, read
# afresh at every update. Nothing that fixes the network, the envs' episodes or the rollout's
# shape (the checkpoint holds those), nor adam_eps (the optimiser's saved state brings its own).
RESUMABLE = ("lr", "linear_lr_decay", "clip", "entropy_coef", "value_loss_coef",
             "max_grad_norm", "clip_value_loss", "ppo_epochs", "num_mini_batch")  # fmt: skip


def resumed_config(config: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """``config`` (a run's stored one) with ``overrides`` for its resume, validated like a new
    run's; ConfigError for a field a resume cannot change or a bad value."""
    fixed = sorted(set(overrides) - set(RESUMABLE))
    if fixed:
        raise ConfigError(
            f"--set {', '.join(fixed)}: a resume cannot change "
            f"{'this field' if len(fixed) == 1 else 'these fields'} (the checkpoint fixes it); "
            f"it can change {', '.join(RESUMABLE)}",
            [(k, "a resume cannot change this field") for k in fixed],
        )
    return make_config(config, **overrides).model_dump()


def load_config_file(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"--config {path}: no such file") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"--config {path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"--config {path}: expected a JSON object of RunConfig fields")
    return data


LEGACY_SIM_VERSION = 1  # the simulator of a stored config (run or checkpoint) older than the field


def sim_version_of(config: dict) -> int:
    """The simulator version a stored config (a run's, a checkpoint's) was made for."""
    return int(config.get("sim_version", LEGACY_SIM_VERSION))
