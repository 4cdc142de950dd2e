"""`avnav study`: claims between fusions of tagged runs, tested as one Holm family."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import episode_row

from backend.cli import main as backend_main
from backend.store import Store
from backend.study import Claim, family, markdown, study_runs, verdict
from trainer import stats
from trainer.presets import preset_config

EPISODES = 6


def make_study(store: Store, means: dict[str, float], seeds: int = 3, tag: str = "study:t"):
    """Finished unheard runs per fusion, their test SPL per episode around ``means``."""
    rng = np.random.default_rng(1)
    ids = {}
    for fusion, mean in means.items():
        configs = [
            preset_config("smoke", fusion=fusion, sounds="unheard", seed=s) for s in range(seeds)
        ]
        ids[fusion] = store.create_runs(configs, tags=[tag])
        for run in ids[fusion]:
            spl = np.clip(mean + rng.normal(0, 0.02, EPISODES), 0, 1)
            store.add_episodes(
                run,
                [
                    episode_row(str(k), float(v), split="test", sounds="unheard")
                    for k, v in enumerate(spl)
                ],
            )
            store.finish(run, "finished")
    return ids


def test_a_family_of_two_claims_gets_holm_adjusted_verdicts(store: Store):
    ids = make_study(store, {"crfn": 0.60, "concat": 0.40, "crfn-nofc": 0.60})
    (other,) = store.create_runs([preset_config("smoke", fusion="concat", sounds="unheard")])
    store.finish(other, "finished")  # not tagged: not in the study
    runs = study_runs(store, "study:t", "unheard")
    assert {f: [r.id for r in rs] for f, rs in runs.items()} == ids
    results = family(store, runs, [Claim("crfn", "concat"), Claim("crfn", "crfn-nofc")], margin=5)
    p = [r["p"] for r in results]
    assert [r["p_holm"] for r in results] == pytest.approx(stats.holm(p))
    assert min(r["p_holm"] for r in results) == pytest.approx(min(1, 2 * min(p)))
    assert results[0]["difference"]["mean"] == pytest.approx(20, abs=3)
    assert [r["verdict_word"] for r in results] == ["better", "equivalent"]
    table = markdown(results)
    assert table.count("\n") == 4 and "**better**" in table and "**equivalent**" in table
    assert "CRFN (β=0.2) − AV-Nav (concat) (test SPL)" in table


def test_verdict_words_follow_the_preregistered_rule():
    assert verdict(+3.0, 0.01, 0.9, 0.05) == "better"
    assert verdict(-3.0, 0.01, 0.9, 0.05) == "worse"
    assert verdict(+0.5, 0.40, 0.01, 0.05) == "equivalent"
    assert verdict(+1.5, 0.20, 0.30, 0.05) == "inconclusive"


def test_the_cli_prints_the_family_and_says_what_is_missing(store: Store, capsys, settings):
    make_study(store, {"crfn": 0.55, "concat": 0.45})
    assert backend_main(["study", "--tag", "study:t", "--claim", "crfn:concat"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("| claim |") and "AV-Nav (concat)" in out
    assert backend_main(["study", "--tag", "study:t", "--claim", "crfn:crfn-nofc"]) == 2
    assert "no finished crfn-nofc runs (runs: crfn (3), concat (3))" in capsys.readouterr().err
    assert backend_main(["study", "--tag", "study:t", "--claim", "crfn"]) == 2
    assert "write it as A:B" in capsys.readouterr().err
