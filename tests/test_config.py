"""RunConfig, presets and the checks that stop a bad run before it starts."""

import pytest
import torch

from trainer.config import ConfigError, RunConfig, make_config, parse_set
from trainer.presets import PRESETS, preset_config


def test_defaults_are_soundspaces_ppo():
    c = RunConfig()
    assert (c.num_envs, c.rollout_steps, c.num_updates, c.ppo_epochs, c.num_mini_batch) == (
        5,
        150,
        40_000,
        4,
        1,
    )
    assert (c.clip, c.value_loss_coef, c.entropy_coef, c.lr, c.adam_eps) == (
        0.1,
        0.5,
        0.2,
        2.5e-4,
        1e-5,
    )
    assert (c.max_grad_norm, c.gamma, c.gae_lambda, c.checkpoint_interval) == (0.5, 0.99, 0.95, 50)


@pytest.mark.parametrize(
    "overrides,field",
    [
        ({"fusion": "nope"}, "fusion"),
        ({"beta_init": -1}, "beta_init"),
        ({"colour": "red"}, "colour"),
        ({"dataset": "/etc/passwd"}, "dataset"),
        ({"num_envs": 6, "num_mini_batch": 4}, "num_mini_batch"),
        ({"visual": "none", "fusion": "crfn"}, "needs both modalities"),
        ({"visual": "none", "audio": False}, "no input"),
        # Non-finite and absurd values are refused before a run is queued.
        ({"entropy_coef": float("inf")}, "entropy_coef"),
        ({"entropy_coef": 1e309}, "entropy_coef"),
        ({"lr": float("nan")}, "lr"),
        ({"cpus": float("inf")}, "cpus"),
        ({"num_updates": 10**12}, "num_updates"),
        ({"seed": 2**70}, "seed"),
        ({"seed": 2**31}, "seed"),
    ],
)
def test_bad_configs_name_the_field(overrides, field):
    with pytest.raises(ConfigError, match=field):
        make_config(**overrides)


def test_set_parsing():
    assert parse_set(["lr=0.001", "fusion=crfn", "audio=false", "seed=3"]) == {
        "lr": 0.001,
        "fusion": "crfn",
        "audio": False,
        "seed": 3,
    }
    with pytest.raises(ConfigError, match="--set colour: unknown field"):
        parse_set(["colour=red"])
    with pytest.raises(ConfigError, match="expected key=value"):
        parse_set(["lr"])


def test_presets_are_valid_and_match_the_paper():
    for name in PRESETS:
        preset_config(name)
    r = preset_config("replica-depth-crfn")
    assert (r.dataset, r.fusion, r.beta_init, r.num_updates, r.lr, r.num_envs) == (
        "replica-like",
        "crfn",
        0.2,
        40_000,
        2.5e-4,
        5,
    )
    m = preset_config("mp3d-depth-concat-unheard")
    assert (m.dataset, m.sounds, m.fusion, m.num_updates, m.lr, m.num_envs) == (
        "mp3d-like",
        "unheard",
        "concat",
        60_000,
        2.0e-4,
        10,
    )
    assert preset_config("replica-depth-crfn-nofc").fusion == "crfn-nofc"
    assert [preset_config(f"replica-depth-crfn-beta{b}").beta_init for b in (0.1, 0.2, 0.3)] == [
        0.1,
        0.2,
        0.3,
    ]
    assert preset_config("smoke", seed=4).seed == 4
    with pytest.raises(ValueError, match="preset 'replica-depth' is unknown"):
        preset_config("replica-depth")


def test_precision_auto_follows_the_hardware_and_a_run_keeps_its_own(monkeypatch):
    from trainer import hardware

    cpu = torch.device("cpu")
    for flags, expected in (({"avx2"}, "fp32"), ({"avx2", "amx_bf16"}, "bf16"),
                            ({"avx512_bf16"}, "bf16")):  # fmt: skip
        monkeypatch.setattr(hardware, "cpu_info", lambda f=flags: ("a CPU", frozenset(f)))
        assert hardware.resolve_precision("auto", cpu) == expected
        assert hardware.resolve_precision("fp32", cpu) == "fp32"
        # A resumed run trains on in the precision its checkpoint was trained in.
        assert hardware.resolve_precision("auto", cpu, saved="fp32") == "fp32"
        assert hardware.resolve_precision("auto", cpu, saved="bf16") == "bf16"
    # Configs stored before the field said bf16: true/false.
    assert make_config({"bf16": True}).precision == "bf16"
    assert make_config({"bf16": False}).precision == "fp32"
    with pytest.raises(ConfigError, match="precision"):
        make_config(precision="fp16")
