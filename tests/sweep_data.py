"""Sweeps of finished runs made directly in a store (no training): the sweep view's tests."""

from conftest import episode_row

from backend.sweeps import base_config, expand
from trainer.presets import SWEEP_PRESETS

# beta_init-smoke (0.1/0.2/0.3 x 2 seeds): each run's test episodes' SPL, by (beta_init, seed).
TEST_SPL = {
    (0.1, 0): [0.30, 0.50],
    (0.1, 1): [0.42, 0.58],
    (0.2, 0): [0.60, 0.80],
    (0.2, 1): [0.55, 0.65],
    (0.3, 0): [0.20, 0.40],
    (0.3, 1): [0.35, 0.45],
}


def make_sweep(store, preset: str, grid: dict, seeds: int, name: str, spl) -> tuple[int, list]:
    """A sweep queued as POST /api/sweeps would, its runs finished with test episodes whose
    SPL ``spl(config)`` gives (a list per run) and a val/spl curve ending at its mean / 2."""
    base = base_config(preset, {})
    configs = expand(base, grid, seeds)
    sweep = {"base_config": base, "grid": grid, "seeds": seeds}
    ids = store.create_runs(configs, preset, name, [], sweep)
    for run, config in zip(ids, configs, strict=True):
        values = spl(config)
        rows = [episode_row(str(k), v, split="test") for k, v in enumerate(values)]
        # An older checkpoint's test episodes: not the best val checkpoint's, not scored.
        rows += [episode_row(str(k), 0.0, checkpoint=1, split="test") for k in range(2)]
        store.add_episodes(run, rows)
        mean = sum(values) / len(values)
        store.add_points(run, [(1, 16, "val/spl", 0.1), (2, 32, "val/spl", mean / 2)])
        store.finish(run, "finished")
    return store.get_run(ids[0]).sweep_id, ids


def beta_sweep(store) -> tuple[int, list]:
    """The beta_init-smoke preset's sweep: 3 values x 2 seeds."""
    p = SWEEP_PRESETS["beta_init-smoke"]
    return make_sweep(store, p["preset"], p["grid"], p["seeds"], "beta_init-smoke",
                      lambda c: TEST_SPL[(c.beta_init, c.seed)])  # fmt: skip


def two_field_sweep(store) -> tuple[int, list]:
    """beta_init x lr, 2 x 2, one seed: SPL rises with beta_init, falls with lr."""
    grid = {"beta_init": [0.1, 0.3], "lr": [0.0005, 0.001]}
    return make_sweep(store, "smoke", grid, 1, "two-field",
                      lambda c: [c.beta_init + (0.4 if c.lr < 0.001 else 0.0)] * 2)  # fmt: skip
