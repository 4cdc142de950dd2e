"""Presets: named runs as plain data (overrides of ``RunConfig``'s SoundSpaces defaults).

The paper's experiments first (Table 1 and the ablations of Tables 2-3 and the beta_init
study), at the paper's scale: Replica 40,000 updates at lr 2.5e-4 with 5 envs, MP3D 60,000
updates at lr 2.0e-4 with 10 envs (SoundSpaces uses 40,000 for MP3D; the CRFN paper 60,000).
Then ``*-quick`` variants sized for a 2-core CPU, and ``smoke`` for tests.
"""

from __future__ import annotations

from .config import RunConfig, make_config
from .fusions import FUSIONS

REPLICA = {"dataset": "replica-like", "num_envs": 5, "num_updates": 40_000, "lr": 2.5e-4}
MP3D = {"dataset": "mp3d-like", "num_envs": 10, "num_updates": 60_000, "lr": 2.0e-4}
# The paper's fusions (Table 1 and its "w/o fusion controller" row), from the one table.
PAPER_FUSIONS = {
    name: spec.preset_label or spec.label for name, spec in FUSIONS.items() if spec.in_paper
}
# Sized for a 2-core CPU (docs/BENCHMARKS.md has what they reach). SoundSpaces' settings need
# millions of frames; these learn tiny in about a hundred thousand:
# - no value-loss clipping: habitat's clip lets a value move 0.1 per update, far too slow for
#   returns of 10 (the success reward), so the critic cannot tell stopping early from going on;
# - He init: habitat's init starts the features ~0.6x smaller per layer (0.04 after the audio
#   CNN), so the policy first sees a near-constant input;
# - a STOP logit starting at -2.5: with STOP at 1/4, random episodes end after ~4 steps and
#   never reach a goal >= 8 moves away;
# - 16 envs x 64 steps, 4 epochs; constant lr and clip on tiny (it learns in 100 updates), but
#   SoundSpaces' linear decay on replica-like: at a constant 5e-4 the policy kept moving between
#   val checks (SR 79-98 %) and its SNA stayed below the Direction Follower's; decayed, the
#   400-update run ends at its best (docs/BENCHMARKS.md).
QUICK = {
    "num_envs": 16,
    "rollout_steps": 64,
    "ppo_epochs": 4,
    "num_mini_batch": 2,
    "clip": 0.2,
    "entropy_coef": 0.01,
    "lr": 5e-4,
    "linear_lr_decay": False,
    "linear_clip_decay": False,
    "clip_value_loss": False,
    "init": "he",
    "stop_logit_init": -2.5,
    "max_episode_steps": 150,
    "checkpoint_interval": 25,
    "eval_interval": 50,
    "eval_episodes": 100,
}

PRESETS: dict[str, dict] = {}


def _add(name: str, group: str, label: str, config: dict) -> None:
    PRESETS[name] = {"group": group, "label": label, "config": config}


for _ds, _base, _title in (("replica", REPLICA, "Replica"), ("mp3d", MP3D, "MP3D")):
    for _sounds in ("heard", "unheard"):
        _suffix = "" if _sounds == "heard" else "-unheard"
        _table = f"Table 1 - {_title} depth, {'telephone' if _sounds == 'heard' else 'unheard'}"
        for _fusion, _label in PAPER_FUSIONS.items():
            group = _table if _fusion != "crfn-nofc" else f"w/o fusion controller - {_title}"
            _add(
                f"{_ds}-depth-{_fusion}{_suffix}",
                group,
                f"{_label} ({_title}, {_sounds})",
                {**_base, "fusion": _fusion, "sounds": _sounds},
            )
    for _beta in (0.1, 0.2, 0.3):
        _add(
            f"{_ds}-depth-crfn-beta{_beta}",
            f"beta_init 0.1/0.2/0.3 - {_title}",
            f"CRFN, beta_init {_beta} ({_title}, heard)",
            {**_base, "fusion": "crfn", "beta_init": _beta},
        )

DECAY = {"linear_lr_decay": True, "linear_clip_decay": True}
# Replica-like's compute per frame, chosen by time to val SPL 0.60 over three seeds a side
# (benchmarks/bench_time_to_result.py, docs/BENCHMARKS.md "Time to result"): 32 envs x 32 steps
# and one PPO epoch in 8 mini-batches of 4 envs x 32 steps, in bf16 where the CPU has it,
# reached it 7.4x sooner than 16 x 64 steps with 4 epochs x 2 mini-batches in fp32, after
# fewer frames, and ended no lower. Tiny keeps QUICK: it learns in 100 updates as it is.
REPLICA_QUICK = {
    "num_envs": 32,
    "rollout_steps": 32,
    "ppo_epochs": 1,
    "num_mini_batch": 8,
    "precision": "auto",
}
for _ds, _dataset, _updates, _schedule in (
    ("replica", "replica-like", 400, {**DECAY, **REPLICA_QUICK}),
    ("tiny", "tiny", 150, {}),
):
    for _fusion in ("concat", "crfn"):
        _add(
            f"{_ds}-depth-{_fusion}-quick",
            "Quick (2-core CPU)",
            f"{PAPER_FUSIONS[_fusion]} on {_dataset}, CPU-sized",
            {
                "dataset": _dataset,
                "fusion": _fusion,
                **QUICK,
                **_schedule,
                "num_updates": _updates,
            },
        )

# The controls a reviewer asks for (CRFN with its betas frozen; concat with CRFN's parameter
# count), at the quick replica-like settings the study's runs used.
for _fusion in ("crfn-fixed", "concat-matched"):
    _add(
        f"replica-depth-{_fusion}-quick",
        "Quick (2-core CPU)",
        f"{FUSIONS[_fusion].label.format(beta_init=0.2)} on replica-like, CPU-sized",
        {"dataset": "replica-like", "fusion": _fusion, **QUICK, **DECAY, **REPLICA_QUICK,
         "num_updates": 400},
    )  # fmt: skip

_add(
    "smoke",
    "Tests",
    "A few updates on tiny (under a minute on 2 cores)",
    {
        "dataset": "tiny",
        "fusion": "crfn",
        "num_envs": 2,
        "rollout_steps": 8,
        "num_updates": 3,
        "ppo_epochs": 1,
        "max_episode_steps": 40,
        "eval_max_episode_steps": 40,
        "checkpoint_interval": 2,
        "eval_interval": 0,
        "eval_episodes": 3,
        "test_episodes": 3,
        "train_episode_log_interval": 1,
    },
)


def preset_config(name: str, **overrides) -> RunConfig:
    """The ``RunConfig`` of a preset, with ``overrides`` applied; unknown names are an error."""
    if name not in PRESETS:
        close = [p for p in PRESETS if name.split("-")[0] in p][:5]
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        raise ValueError(f"preset {name!r} is unknown{hint}; `avnav presets` lists them")
    return make_config(PRESETS[name]["config"], **overrides)


# ---- sweep presets: a preset, a grid and seeds, queued together as one sweep ----------------
# The paper's beta_init ablation: CRFN with its modality weights starting at 0.1, 0.2 and 0.3
# (the values of the "beta_init 0.1/0.2/0.3" presets above; 0.2 is the paper's default). The
# paper does not say how many seeds; 3 is the least that gives a Student-t interval with more
# than one degree of freedom (`--seeds` / the form's seeds change it).
BETA_INITS = [0.1, 0.2, 0.3]
SWEEP_PRESETS: dict[str, dict] = {
    f"beta_init{_suffix}": {
        "label": f"CRFN's beta_init ablation, 0.1/0.2/0.3 x {_seeds} seeds ({_where})",
        "preset": _preset,
        "grid": {"beta_init": BETA_INITS},
        "seeds": _seeds,
    }
    for _suffix, _preset, _seeds, _where in (
        ("", "replica-depth-crfn", 3, "Replica, the paper's scale"),
        ("-mp3d", "mp3d-depth-crfn", 3, "MP3D, the paper's scale"),
        ("-quick", "replica-depth-crfn-quick", 3, "replica-like, CPU-sized"),
        ("-smoke", "smoke", 2, "tiny smoke runs, for tests"),
    )
}
