"""The export of a Compare view is the view (issue 43, point 1): the curves CSV's smoothed
numbers are those the page computes (frontend/src/series.ts run by node) from its own API
requests, one curve per run and seed groups, on unevenly spaced val checks."""

import pytest
from page_series import assert_export_is_the_page, compile_series

from trainer.presets import preset_config


@pytest.fixture(scope="module")
def series_js(tmp_path_factory):
    return compile_series(tmp_path_factory.mktemp("series"))


def test_the_curves_export_smooths_as_the_page_draws(client, store, series_js):
    configs = [preset_config("smoke", fusion=f, seed=s) for f in ("crfn", "concat") for s in (0, 1)]
    ids = store.create_runs(configs)
    # Val checks every 1, 2, 3, 5, ... updates (a resumed run checks densely again), one seed
    # stopping early: the group's n falls from 2 to 1 where it stops.
    steps = {0: [1, 2, 3, 5, 8, 13, 21], 1: [1, 2, 3, 5, 8], 2: [2, 4, 6, 8, 9, 10], 3: [2, 4, 6]}
    for i, run in enumerate(ids):
        store.add_points(run, [(u, 16 * u + i, "val/spl", 0.03 * u + 0.05 * i) for u in steps[i]])
    for axis in ("update", "env_steps"):
        compared = assert_export_is_the_page(client, series_js, ids, "val/spl", axis, 0.6)
        assert compared >= 34  # 21 measured points, 13 steps of the two groups
