"""scripts/pilot_review.py: the v2 pilot's registered answers from its runs (docs/STUDY-v2.md)."""

import subprocess
import sys
from pathlib import Path

import pytest
from test_study import make_study

from backend.models import Run
from backend.store import Store
from trainer import stats

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
import pilot_review  # noqa: E402


def curve(update: int, rise: float) -> float:
    return 10 * min(update, 1200) / 100 + rise * max(update - 1200, 0) / 100


def pilot(store: Store, concat_rise: float) -> dict:
    """Three seeds an arm, trained to update 1,600, val SPL checked every 50 updates: rising
    10 points per 100 updates to update 1,200, then crfn flat and concat rising ``concat_rise``
    (each seed with a wobble of its size that leaves the slope as it is)."""
    ids = make_study(store, {"concat": 0.45, "crfn": 0.50}, seeds=3, tag=pilot_review.TAG)
    with store.write() as s:
        for run in s.query(Run):
            run.update, run.num_updates = 1600, 1600
    for fusion, runs in ids.items():
        for seed, run in enumerate(runs):
            rise = concat_rise if fusion == "concat" else 0.0
            points = [
                (u, 1024 * u, "val/spl", (curve(u, rise) + (-1) ** (u // 50) * seed) / 100)
                for u in range(50, 1601, 50)
            ]
            store.add_points(run, points)
    return ids


def test_slopes_plateau_rule_and_seed_sd_follow_the_registration(store: Store):
    pilot(store, concat_rise=2.0)
    r = pilot_review.review(store)
    assert [row["fusion"] for row in r["runs"]] == ["concat"] * 3 + ["crfn"] * 3
    # The least-squares slope over updates 1,200-1,600 only, in points per 100 updates.
    concat, crfn = r["arms"]["concat"], r["arms"]["crfn"]
    assert concat["slopes"] == pytest.approx([2.0, 2.0, 2.0])
    assert crfn["slopes"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9) and crfn["plateaus"]
    assert concat["plateaus"] is False  # a mean above 1 point per 100 updates
    assert r["answer"]["complete"] and r["answer"]["plateau"] is False
    # The end seed SD: the test SPL of each run, pooled over the two arms.
    assert r["seed_sd"] == pytest.approx(stats.pooled_sd([concat["scores"], crfn["scores"]]))
    text = pilot_review.markdown(r)
    assert "**The pilot does not plateau; the end seed SD is" in text
    assert "| concat | 3 |" in text and "no verdict" in text


def test_a_run_short_of_the_window_s_end_has_no_slope_and_the_pilot_no_answer(store: Store):
    ids = pilot(store, concat_rise=0.0)
    with store.write() as s:
        s.get(Run, ids["crfn"][2]).update = 1550  # still training the last quarter
    r = pilot_review.review(store)
    assert r["runs"][-1]["slope"] is None and r["arms"]["crfn"]["plateaus"] is None
    assert r["arms"]["concat"]["plateaus"] is True and r["answer"]["plateau"] is None
    assert "plateau unknown" in pilot_review.markdown(r)  # not "does not plateau"


def test_the_cli_reads_a_database_and_says_when_there_are_no_bundles(store: Store, tmp_path):
    pilot(store, concat_rise=0.0)
    script = str(ROOT / "scripts" / "pilot_review.py")
    out = subprocess.run([sys.executable, script, "--database", store.url],
                         capture_output=True, text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "**The pilot plateaus; the end seed SD is" in out.stdout
    empty = subprocess.run([sys.executable, script, "--bundles", str(tmp_path)],
                           capture_output=True, text=True, timeout=120)  # fmt: skip
    assert empty.returncode == 2 and "no bundles there yet" in empty.stderr
